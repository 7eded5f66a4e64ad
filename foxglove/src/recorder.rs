//! `--record FILE.mcap`: the topics written to chunked, zstd-compressed MCAP files, rotated
//! to numbered files at a size limit.
//!
//! Without per-chunk message indexes: they are 16 uncompressed bytes per message, 80 B a
//! cycle over the five per-cycle topics, a quarter of the file (measured: 396 B a cycle with
//! them, 315 without, against the CSV's 371). Readers (Foxglove, PyPI's `mcap`, `mcap` CLI)
//! find messages through the chunk index and decompress the chunk, which they do anyway.
//!
//! The Foxglove SDK's writer reports an I/O error only to its log, and a recorder that
//! silently stops is the failure an operator must hear about at once. So the file sits
//! behind `WatchedFile`, which remembers the first error and counts the bytes (for the
//! rotation); `McapRecorder::check` turns both into a `Result` after every write.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{self, BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use balance_client::messages::trace::{CycleRecord, TransitionTrace};
use foxglove::{McapCompression, McapWriteOptions, McapWriter, McapWriterHandle};

use crate::topics::Topics;

/// Chunk size: about half a second of cycles at 1 kHz before compression, so a SIGKILL loses
/// at most the open chunk, and zstd sees enough repetition to compress well.
const CHUNK_BYTES: u64 = 512 * 1024;

/// What the watched file saw: bytes written, and the first error.
#[derive(Debug, Default)]
struct Watch {
    bytes: u64,
    error: Option<io::Error>,
}

/// A buffered file that remembers its first error and counts its bytes.
struct WatchedFile {
    inner: BufWriter<File>,
    watch: Arc<Mutex<Watch>>,
}

impl WatchedFile {
    fn note<T>(&self, result: io::Result<T>) -> io::Result<T> {
        if let Err(e) = &result {
            let mut w = self.watch.lock().unwrap_or_else(|p| p.into_inner());
            if w.error.is_none() {
                w.error = Some(io::Error::new(e.kind(), e.to_string()));
            }
        }
        result
    }
}

impl Write for WatchedFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let result = self.inner.write(buf);
        if let Ok(n) = result {
            self.watch.lock().unwrap_or_else(|p| p.into_inner()).bytes += n as u64;
        }
        self.note(result)
    }
    fn flush(&mut self) -> io::Result<()> {
        let result = self.inner.flush();
        self.note(result)
    }
}

impl Seek for WatchedFile {
    fn seek(&mut self, pos: SeekFrom) -> io::Result<u64> {
        let result = self.inner.seek(pos);
        self.note(result)
    }
}

/// The `index`-th file of a rotated recording: `run.mcap`, then `run.1.mcap`, `run.2.mcap`...
pub fn rotated_path(base: &Path, index: u32) -> PathBuf {
    if index == 0 {
        return base.to_path_buf();
    }
    tagged_path(base, &index.to_string())
}

/// `base` with `tag` before its extension (`run.mcap` → `run.<tag>.mcap`; `x` → `x.<tag>`), so
/// that every file of one recording sorts and opens beside the others: the rotated files, and
/// `balance-sim --record`'s one file per controller.
pub fn tagged_path(base: &Path, tag: &str) -> PathBuf {
    let stem = base
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let name = match base.extension() {
        Some(ext) => format!("{stem}.{tag}.{}", ext.to_string_lossy()),
        None => format!("{stem}.{tag}"),
    };
    base.with_file_name(name)
}

/// Counts of one file, written into it as the `balanced.recording` metadata record when it
/// is closed, so a reader knows what the file should hold without another source.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FileCounts {
    /// Cycles logged (one message on each per-cycle topic).
    pub cycles: u64,
    /// Cycles the daemon's ring dropped before they reached the recorder (no message).
    pub dropped_cycles: u64,
    /// Transitions logged on `/mode`.
    pub transitions: u64,
}

/// An MCAP recording of [`Topics`], rotated at a size limit.
pub struct McapRecorder {
    topics: Topics,
    base: PathBuf,
    max_bytes: Option<u64>,
    index: u32,
    handle: Option<McapWriterHandle<WatchedFile>>,
    watch: Arc<Mutex<Watch>>,
    counts: FileCounts,
    files: Vec<PathBuf>,
}

impl McapRecorder {
    /// Creates (truncates, like every output of the daemon) `path` and starts recording. `max_bytes` rotates to `path.1.mcap`, `path.2.mcap`... once a file reaches
    /// it (checked after every cycle, so a file ends at most a chunk past the limit).
    pub fn create(path: &Path, max_bytes: Option<u64>, process: &str) -> io::Result<Self> {
        let topics = Topics::new(process);
        let mut recorder = McapRecorder {
            topics,
            base: path.to_path_buf(),
            max_bytes,
            index: 0,
            handle: None,
            watch: Arc::default(),
            counts: FileCounts::default(),
            files: Vec::new(),
        };
        recorder.open()?;
        Ok(recorder)
    }

    fn open(&mut self) -> io::Result<()> {
        let path = rotated_path(&self.base, self.index);
        let file = File::create(&path)
            .map_err(|e| io::Error::new(e.kind(), format!("{}: {e}", path.display())))?;
        self.watch = Arc::default();
        let writer = WatchedFile {
            inner: BufWriter::new(file),
            watch: Arc::clone(&self.watch),
        };
        let options = McapWriteOptions::new()
            .compression(Some(McapCompression::Zstd))
            .chunk_size(Some(CHUNK_BYTES))
            .emit_message_indexes(false);
        let handle = McapWriter::with_options(options)
            .context(self.topics.context())
            .create(writer)
            .map_err(|e| io::Error::other(format!("{}: {e}", path.display())))?;
        self.handle = Some(handle);
        self.counts = FileCounts::default();
        self.files.push(path);
        Ok(())
    }

    /// The first error the open file saw, if any.
    fn check(&self) -> io::Result<()> {
        let w = self.watch.lock().unwrap_or_else(|p| p.into_inner());
        match &w.error {
            Some(e) => Err(io::Error::new(
                e.kind(),
                format!("{}: {e}", self.current_path().display()),
            )),
            None => Ok(()),
        }
    }

    fn current_path(&self) -> &Path {
        self.files.last().map_or(&self.base, |p| p.as_path())
    }

    /// Logs one cycle at `unix_ns`, then rotates if the file is full.
    pub fn write_cycle(&mut self, record: &CycleRecord, unix_ns: u64) -> io::Result<()> {
        self.counts.dropped_cycles += record.ring_dropped_before;
        self.topics.log_cycle(record, unix_ns);
        self.counts.cycles += 1;
        self.check()?;
        let full = {
            let w = self.watch.lock().unwrap_or_else(|p| p.into_inner());
            self.max_bytes.is_some_and(|max| w.bytes >= max)
        };
        if full {
            self.close_file()?;
            self.index += 1;
            self.open()?;
        }
        Ok(())
    }

    /// Logs one transition on `/mode` at `unix_ns`.
    pub fn write_transition(
        &mut self,
        transition: &TransitionTrace,
        unix_ns: u64,
    ) -> io::Result<()> {
        self.topics.log_transition(transition, unix_ns);
        self.counts.transitions += 1;
        self.check()
    }

    /// Ends the open chunk and hands the bytes to the operating system: what a SIGKILL after
    /// this call can no longer lose (the file then lacks only its index, which readers
    /// rebuild by scanning).
    pub fn flush(&mut self) -> io::Result<()> {
        if let Some(h) = &self.handle {
            h.flush()
                .map_err(|e| io::Error::other(format!("{}: {e}", self.current_path().display())))?;
        }
        self.check()
    }

    fn close_file(&mut self) -> io::Result<()> {
        let Some(handle) = self.handle.take() else {
            return Ok(());
        };
        let c = self.counts;
        let metadata = BTreeMap::from([
            ("cycles".to_owned(), c.cycles.to_string()),
            ("dropped_cycles".to_owned(), c.dropped_cycles.to_string()),
            ("transitions".to_owned(), c.transitions.to_string()),
            ("file_index".to_owned(), self.index.to_string()),
        ]);
        let path = self.current_path().to_path_buf();
        let wrap =
            |e: foxglove::FoxgloveError| io::Error::other(format!("{}: {e}", path.display()));
        handle
            .write_metadata("balanced.recording", metadata)
            .map_err(wrap)?;
        let mut file = handle.close().map_err(wrap)?;
        file.flush()?;
        self.check()
    }

    /// Closes the recording (the open file gets its index and counts) and returns every file
    /// written, in order.
    pub fn finish(mut self) -> io::Result<Vec<PathBuf>> {
        self.close_file()?;
        Ok(std::mem::take(&mut self.files))
    }

    /// The files written so far, the open one last.
    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::read::read_recording;

    fn temp_dir(name: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("balance-foxglove-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn record(seq: u64) -> CycleRecord {
        CycleRecord {
            seq,
            stamp_ns: 1_000_000 * seq,
            woke_ns: 1_000_000 * seq + 20_000,
            published_ns: 1_000_000 * seq + 50_000,
            // Values whose shortest decimal form a default float parser reads one ulp off.
            state: [seq as f64 * 1e-3, 0.1 + 0.2, 0.01, 1.0 / 3.0, 2e-308, 0.0],
            i_l_a: 0.1,
            i_r_a: -0.1,
            ..CycleRecord::default()
        }
    }

    #[test]
    fn rotated_names_keep_the_extension() {
        let base = Path::new("/var/log/run.mcap");
        assert_eq!(rotated_path(base, 0), base);
        assert_eq!(rotated_path(base, 2), Path::new("/var/log/run.2.mcap"));
        assert_eq!(rotated_path(Path::new("x"), 1), Path::new("x.1"));
        assert_eq!(
            tagged_path(base, "ahsmc"),
            Path::new("/var/log/run.ahsmc.mcap")
        );
    }

    #[test]
    fn every_cycle_is_read_back_across_rotated_files() {
        let dir = temp_dir("rotate");
        let base = dir.join("run.mcap");
        let mut rec = McapRecorder::create(&base, Some(64 * 1024), "test").unwrap();
        for seq in 1..=5_000 {
            rec.write_cycle(&record(seq), 1_700_000_000_000_000_000 + seq * 1_000_000)
                .unwrap();
        }
        let files = rec.finish().unwrap();
        assert!(files.len() > 1, "64 KiB files should rotate: {files:?}");
        let mut seqs = Vec::new();
        for f in &files {
            let r = read_recording(f).unwrap();
            assert_eq!(
                r.metadata_cycles(),
                Some(r.cycles.len() as u64),
                "{}",
                f.display()
            );
            seqs.extend(r.cycles.iter().map(|c| c.state.seq));
            for c in &r.cycles {
                let written = record(c.state.seq).state;
                let read = c.state.state_array();
                assert_eq!(
                    read.map(f64::to_bits),
                    written.map(f64::to_bits),
                    "bit for bit"
                );
                // Each cycle's /reference pairs with its /state.
                assert_eq!(c.reference.seq, c.state.seq);
            }
        }
        assert_eq!(seqs, (1..=5_000).collect::<Vec<_>>());
        std::fs::write(dir.join("not.mcap"), "t,i_l,i_r\n0,0,0\n").unwrap();
        let e = read_recording(&dir.join("not.mcap")).unwrap_err();
        assert!(e.to_string().contains("is not an MCAP file"), "{e}");
    }

    #[test]
    fn a_full_disk_is_an_error_not_silence() {
        if !Path::new("/dev/full").exists() {
            return;
        }
        // /dev/full accepts the open and fails every write with ENOSPC, like a full disk.
        let topics = Topics::new("test");
        let watch: Arc<Mutex<Watch>> = Arc::default();
        let file = std::fs::OpenOptions::new()
            .write(true)
            .open("/dev/full")
            .unwrap();
        let writer = WatchedFile {
            inner: BufWriter::with_capacity(16, file),
            watch: Arc::clone(&watch),
        };
        let handle = McapWriter::new().context(topics.context()).create(writer);
        // Either the header write fails at once or the first flush does; both must surface.
        if let Ok(h) = handle {
            topics.log_cycle(&record(1), 1);
            let _ = h.flush();
        }
        assert!(watch.lock().unwrap().error.is_some());
    }
}
