//! Reading a recording back: what `balance-sim replay` and the tests need from an MCAP file
//! written by [`McapRecorder`](crate::McapRecorder) (or cut short by a SIGKILL).

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

use foxglove::messages::Log;
use foxglove::Decode;
use mcap::read::{LinearReader, Options};
use mcap::records::Record;

use crate::topics::{self, CommandMessage, ReferenceMessage, StateMessage};

/// One recorded cycle: its `/state`, the `/command` that answered it and the `/reference` the
/// controller tracked (all `null` where the writer had none).
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedCycle {
    /// The message's log time, Unix ns.
    pub log_time_ns: u64,
    pub state: StateMessage,
    pub command: CommandMessage,
    pub reference: ReferenceMessage,
}

/// What a recording holds.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    /// Cycles in the order they were written.
    pub cycles: Vec<RecordedCycle>,
    /// Messages per topic.
    pub messages_per_topic: BTreeMap<String, u64>,
    /// The `/mode` messages' text, in order.
    pub transitions: Vec<String>,
    /// Metadata records by name (the recorder writes `balanced.recording` at close).
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
}

impl Recording {
    /// The cycle count the recorder wrote into the file at close; `None` for a file that was
    /// never closed (the writer was killed).
    pub fn metadata_cycles(&self) -> Option<u64> {
        self.metadata
            .get("balanced.recording")
            .and_then(|m| m.get("cycles"))
            .and_then(|v| v.parse().ok())
    }
}

/// Why a recording cannot be read; names the file.
#[derive(Debug)]
pub struct ReadError {
    pub file: PathBuf,
    pub detail: String,
}

impl fmt::Display for ReadError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.file.display(), self.detail)
    }
}

impl std::error::Error for ReadError {}

/// Reads `path`; a file that is not MCAP is an error, not an empty recording. A file without
/// its end (a killed writer) is read up to its last complete chunk. `/state`, `/command` and
/// `/reference` messages pair in file order (the recorder writes them one after the other for
/// every cycle); a closed file where their counts differ is refused.
pub fn read_recording(path: &Path) -> Result<Recording, ReadError> {
    let err = |detail: String| ReadError {
        file: path.to_path_buf(),
        detail,
    };
    let bytes = std::fs::read(path).map_err(|e| err(e.to_string()))?;
    if !bytes.starts_with(mcap::MAGIC) {
        return Err(err(
            "is not an MCAP file (it does not start with the MCAP magic); \
             `balanced --record FILE.mcap` writes one"
                .into(),
        ));
    }
    let mut recording = Recording {
        metadata: read_metadata(&bytes).map_err(err)?,
        ..Recording::default()
    };
    let messages = read_messages(&bytes, &mut recording).map_err(err)?;
    recording.cycles = messages
        .into_cycles(recording.metadata_cycles().is_some())
        .map_err(err)?;
    Ok(recording)
}

/// The metadata records by name, up to the first record that does not read.
fn read_metadata(bytes: &[u8]) -> Result<BTreeMap<String, BTreeMap<String, String>>, String> {
    let mut metadata = BTreeMap::new();
    let records = LinearReader::new_with_options(bytes, Options::IgnoreEndMagic.into())
        .map_err(|e| e.to_string())?;
    for record in records {
        match record {
            Ok(Record::Metadata(m)) => {
                metadata.insert(m.name, m.metadata);
            }
            Ok(_) => {}
            // A killed writer leaves a torn last record; what came before it stands.
            Err(_) => break,
        }
    }
    Ok(metadata)
}

/// A recording's per-cycle messages, each topic's in file order, not yet paired.
struct CycleMessages {
    /// `/state` with its log time, Unix ns.
    states: Vec<(u64, StateMessage)>,
    commands: Vec<CommandMessage>,
    references: Vec<ReferenceMessage>,
}

/// Decodes every message up to the first that does not read, counting each topic's into
/// `recording` and keeping its `/mode` texts there; returns the per-cycle ones.
fn read_messages(bytes: &[u8], recording: &mut Recording) -> Result<CycleMessages, String> {
    let mut cycle = CycleMessages {
        states: Vec::new(),
        commands: Vec::new(),
        references: Vec::new(),
    };
    let messages = mcap::MessageStream::new_with_options(bytes, Options::IgnoreEndMagic.into())
        .map_err(|e| e.to_string())?;
    for message in messages {
        let Ok(message) = message else { break };
        let topic = message.channel.topic.as_str();
        *recording
            .messages_per_topic
            .entry(topic.to_owned())
            .or_default() += 1;
        let json = |what: &str, e: serde_json::Error| {
            format!("{what} message {} does not decode: {e}", message.sequence)
        };
        match topic {
            topics::STATE => cycle.states.push((
                message.log_time,
                serde_json::from_slice::<StateMessage>(&message.data)
                    .map_err(|e| json(topics::STATE, e))?,
            )),
            topics::COMMAND => cycle.commands.push(
                serde_json::from_slice::<CommandMessage>(&message.data)
                    .map_err(|e| json(topics::COMMAND, e))?,
            ),
            topics::REFERENCE => cycle.references.push(
                serde_json::from_slice::<ReferenceMessage>(&message.data)
                    .map_err(|e| json(topics::REFERENCE, e))?,
            ),
            topics::MODE => {
                let log = Log::decode(&message.data[..])
                    .map_err(|e| format!("/mode message does not decode: {e}"))?;
                recording.transitions.push(log.message);
            }
            _ => {}
        }
    }
    Ok(cycle)
}

impl CycleMessages {
    /// Pairs the messages into cycles. A file that was not `closed` may end between a
    /// cycle's messages, so its incomplete last cycle is dropped; a closed one must pair
    /// exactly.
    fn into_cycles(mut self, closed: bool) -> Result<Vec<RecordedCycle>, String> {
        if !closed {
            let complete = self
                .states
                .len()
                .min(self.commands.len())
                .min(self.references.len());
            self.states.truncate(complete);
            self.commands.truncate(complete);
            self.references.truncate(complete);
        }
        let (states, commands, references) = (self.states, self.commands, self.references);
        if states.len() != commands.len() || states.len() != references.len() {
            return Err(format!(
                "{} /state but {} /command and {} /reference messages: not a balanced \
                 recording, or torn mid-cycle",
                states.len(),
                commands.len(),
                references.len()
            ));
        }
        Ok(states
            .into_iter()
            .zip(commands)
            .zip(references)
            .map(
                |(((log_time_ns, state), command), reference)| RecordedCycle {
                    log_time_ns,
                    state,
                    command,
                    reference,
                },
            )
            .collect())
    }
}
