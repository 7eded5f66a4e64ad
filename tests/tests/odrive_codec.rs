//! balance-odrive's CAN Simple codec against an independent one: Python's `cantools` reading
//! ODrive's published `odrive-cansimple-0.6.10.dbc` (shipped by PyPI's `odrive-can`, both
//! pinned in tests/python/requirements.txt; tests/python/odrive_cantools.py is the Python
//! side).
//!
//! Both directions, a few hundred messages each, from fixed seeds:
//! - Rust encodes, cantools decodes every signal to the value Rust encoded (floats bit for bit
//!   as f32, integers exactly), and re-encodes that decode to Rust's bytes.
//! - cantools encodes values Python chose, Rust decodes them to the same values and encodes
//!   them back to cantools' bytes.
//!
//! One difference is by design and checked as such: the DBC declares 8 bytes for
//! Set_Axis_State and Set_Input_Torque, whose one signal fills 4; Rust sends 4 (as ODrive's
//! example does), so cantools' bytes must be Rust's followed by zeros.

use balance_odrive::can_simple::{CanFrame, Message, MAX_NODE_ID};
use balance_tests::python;
use serde_json::Value;
use std::collections::BTreeMap;
use std::process::Command;

const MESSAGES: usize = 400;

/// A signal's value as the comparison needs it: an f32's bits, or an integer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Sig {
    F32(u32),
    Int(u64),
}

/// The one statement of which field of [`Message`] is which signal of the DBC: the message's
/// DBC name (without `AxisN_`) and its signals.
fn signals(m: &Message) -> (&'static str, BTreeMap<&'static str, Sig>) {
    use Sig::{Int, F32};
    let f = |v: f32| F32(v.to_bits());
    let (name, list): (&str, Vec<(&str, Sig)>) = match *m {
        Message::Heartbeat {
            axis_error,
            axis_state,
            procedure_result,
            trajectory_done,
        } => (
            "Heartbeat",
            vec![
                ("Axis_Error", Int(axis_error.into())),
                ("Axis_State", Int(axis_state.into())),
                ("Procedure_Result", Int(procedure_result.into())),
                ("Trajectory_Done_Flag", Int(trajectory_done.into())),
            ],
        ),
        Message::Estop => ("Estop", vec![]),
        Message::SetAxisState { requested_state } => (
            "Set_Axis_State",
            vec![("Axis_Requested_State", Int(requested_state.into()))],
        ),
        Message::EncoderEstimates {
            pos_turns,
            vel_turns_s,
        } => (
            "Get_Encoder_Estimates",
            vec![
                ("Pos_Estimate", f(pos_turns)),
                ("Vel_Estimate", f(vel_turns_s)),
            ],
        ),
        Message::SetControllerMode {
            control_mode,
            input_mode,
        } => (
            "Set_Controller_Mode",
            vec![
                ("Control_Mode", Int(control_mode.into())),
                ("Input_Mode", Int(input_mode.into())),
            ],
        ),
        Message::SetInputTorque { torque_nm } => {
            ("Set_Input_Torque", vec![("Input_Torque", f(torque_nm))])
        }
        Message::Iq {
            setpoint_a,
            measured_a,
        } => (
            "Get_Iq",
            vec![
                ("Iq_Setpoint", f(setpoint_a)),
                ("Iq_Measured", f(measured_a)),
            ],
        ),
        Message::BusVoltageCurrent {
            voltage_v,
            current_a,
        } => (
            "Get_Bus_Voltage_Current",
            vec![("Bus_Voltage", f(voltage_v)), ("Bus_Current", f(current_a))],
        ),
        Message::ClearErrors { identify } => {
            ("Clear_Errors", vec![("Identify", Int(identify.into()))])
        }
    };
    (name, list.into_iter().collect())
}

/// The signals of one line of the Python side's output.
fn parse_signals(v: &Value) -> BTreeMap<String, Sig> {
    v.as_object()
        .expect("signals is an object")
        .iter()
        .map(|(k, v)| {
            let sig = match v {
                Value::String(s) => Sig::F32(
                    u32::from_str_radix(s.strip_prefix("f32:").expect("f32:XXXXXXXX"), 16)
                        .expect("hex bits"),
                ),
                Value::Number(n) => Sig::Int(n.as_u64().expect("a non-negative integer")),
                other => panic!("signal {k} = {other}"),
            };
            (k.clone(), sig)
        })
        .collect()
}

fn same_signals(ours: &BTreeMap<&str, Sig>, theirs: &BTreeMap<String, Sig>) -> bool {
    ours.len() == theirs.len()
        && ours
            .iter()
            .all(|(k, v)| theirs.get(*k).is_some_and(|t| t == v))
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn unhex(text: &str) -> Vec<u8> {
    (0..text.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&text[i..i + 2], 16).expect("hex"))
        .collect()
}

/// `ours` is a prefix of cantools' `dbc_bytes`, the rest zero padding (see the module doc).
fn same_bytes_but_padding(ours: &[u8], dbc_bytes: &[u8]) -> bool {
    dbc_bytes.len() >= ours.len()
        && dbc_bytes[..ours.len()] == *ours
        && dbc_bytes[ours.len()..].iter().all(|b| *b == 0)
}

/// SplitMix64: a fixed sequence, so a failure names a message that the next run shows again.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
    fn u32(&mut self) -> u32 {
        self.next() as u32
    }
    /// A finite f32: now and then a special value, otherwise random bits.
    fn f32(&mut self) -> f32 {
        const SPECIAL: [f32; 7] = [0.0, -0.0, 1.0, -1.0, 0.1, f32::MAX, f32::MIN_POSITIVE];
        if self.below(8) == 0 {
            return SPECIAL[self.below(SPECIAL.len() as u64) as usize];
        }
        loop {
            let v = f32::from_bits(self.u32());
            if v.is_finite() {
                return v;
            }
        }
    }
    fn message(&mut self) -> Message {
        match self.below(9) {
            0 => Message::Heartbeat {
                axis_error: self.u32(),
                // One byte on the wire.
                axis_state: self.below(256) as u32,
                procedure_result: self.below(256) as u8,
                trajectory_done: self.below(2) == 1,
            },
            1 => Message::Estop,
            2 => Message::SetAxisState {
                requested_state: self.u32(),
            },
            3 => Message::EncoderEstimates {
                pos_turns: self.f32(),
                vel_turns_s: self.f32(),
            },
            4 => Message::SetControllerMode {
                control_mode: self.u32(),
                input_mode: self.u32(),
            },
            5 => Message::SetInputTorque {
                torque_nm: self.f32(),
            },
            6 => Message::Iq {
                setpoint_a: self.f32(),
                measured_a: self.f32(),
            },
            7 => Message::BusVoltageCurrent {
                voltage_v: self.f32(),
                current_a: self.f32(),
            },
            _ => Message::ClearErrors {
                identify: self.below(2) == 1,
            },
        }
    }
}

/// Runs the Python side; its output lines after the first, which must name the 0.6.10 DBC.
fn run_cantools(args: &[&str]) -> Option<Vec<Value>> {
    let python = python::or_skip(python::python(), "cantools and odrive-can")?;
    let out = Command::new(python)
        .arg(python::script("odrive_cantools.py"))
        .args(args)
        .output()
        .expect("run odrive_cantools.py");
    assert!(
        out.status.success(),
        "odrive_cantools.py {args:?} failed: {}",
        balance_tests::text(&out.stderr)
    );
    let mut lines = balance_tests::text(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str::<Value>(l).expect("a JSON line"))
        .collect::<Vec<_>>();
    let header = lines.remove(0);
    assert_eq!(header["version"], "0.6.10", "{header}");
    Some(lines)
}

#[test]
fn cantools_reads_what_rust_encodes_and_encodes_it_back_to_the_same_bytes() {
    let mut rng = Rng(0x0D21_7E00_CA57_0015);
    let sent: Vec<(u8, Message, CanFrame)> = (0..MESSAGES)
        .map(|_| {
            let node = rng.below(u64::from(MAX_NODE_ID) + 1) as u8;
            let m = rng.message();
            (node, m, m.encode(node))
        })
        .collect();
    let dir = std::env::temp_dir().join(format!("odrive-codec-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let frames = dir.join("frames.txt");
    let text: String = sent
        .iter()
        .map(|(node, _, f)| {
            let data = if f.payload().is_empty() {
                "-".to_owned()
            } else {
                hex(f.payload())
            };
            format!("{node} {:03x} {data}\n", f.id)
        })
        .collect();
    std::fs::write(&frames, text).unwrap();
    let Some(decoded) = run_cantools(&["decode", frames.to_str().unwrap()]) else {
        return;
    };
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(decoded.len(), sent.len());
    for ((node, m, frame), theirs) in sent.iter().zip(&decoded) {
        let (name, ours) = signals(m);
        assert_eq!(theirs["name"], name, "{frame:?} {m:?}");
        // The DBC spells out nodes 0..7; there its frame id must be ours.
        let dbc_id = theirs["dbc_frame_id"].as_u64().unwrap();
        let expected_id = if *node < 8 { frame.id } else { frame.id & 0x1F };
        assert_eq!(dbc_id, u64::from(expected_id), "{frame:?}");
        let their_signals = parse_signals(&theirs["signals"]);
        assert!(
            same_signals(&ours, &their_signals),
            "{frame:?}: Rust encoded {m:?} = {ours:?}, cantools decoded {their_signals:?}"
        );
        let encoded = unhex(theirs["encoded"].as_str().unwrap());
        assert!(
            same_bytes_but_padding(frame.payload(), &encoded),
            "{m:?}: Rust {frame:?}, cantools re-encoded {}",
            hex(&encoded)
        );
    }
}

#[test]
fn rust_reads_what_cantools_encodes_and_encodes_it_back_to_the_same_bytes() {
    let Some(lines) = run_cantools(&["encode", "20260915", &MESSAGES.to_string()]) else {
        return;
    };
    assert_eq!(lines.len(), MESSAGES);
    for line in &lines {
        let data = unhex(line["data"].as_str().unwrap());
        let mut frame = CanFrame {
            id: line["id"].as_u64().unwrap() as u16,
            rtr: false,
            len: data.len() as u8,
            data: [0; 8],
        };
        frame.data[..data.len()].copy_from_slice(&data);
        let (node, m) =
            Message::decode(&frame).unwrap_or_else(|e| panic!("cantools' {frame:?} ({line}): {e}"));
        assert_eq!(u64::from(node), line["node"].as_u64().unwrap(), "{line}");
        let (name, ours) = signals(&m);
        assert_eq!(line["name"], name, "{line}");
        let chosen = parse_signals(&line["signals"]);
        assert!(
            same_signals(&ours, &chosen),
            "cantools encoded {chosen:?} as {frame:?}, Rust decoded {m:?} = {ours:?}"
        );
        let back = m.encode(node);
        assert!(
            same_bytes_but_padding(back.payload(), &data),
            "{m:?}: cantools {frame:?}, Rust re-encoded {back:?}"
        );
    }
}
