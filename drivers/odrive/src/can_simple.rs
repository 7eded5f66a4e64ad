//! ODrive's CAN Simple protocol (firmware 0.6, the layout of ODrive's published
//! `odrive-cansimple-0.6.x.dbc`): the frames a balancing driver sends and reads, encoded and
//! decoded without allocation.
//!
//! A frame's 11-bit id is `node_id << 5 | cmd_id`; payloads are little-endian, floats IEEE-754
//! `f32`. Requests for a cyclic message (encoder estimates, Iq, bus voltage) are remote frames
//! (RTR) with the id of the message they ask for and its length.
//!
//! No crate was used: `odrive_can_driver` 0.3 needs rustc 1.98 (cargo resolves its 0.1 on our
//! 1.95, which lacks the 0.6 layout), `odrive-messages` pulls deku for eight messages, and
//! `odrive-cansimple` is abandoned. `tests/golden_frames.rs` checks this module against the
//! frames of ODrive's documentation, frames a real ODrive sent, and frames derived by hand from
//! ODrive's DBC; `tests/tests/odrive_codec.rs` (workspace root) against Python's `cantools`
//! reading that DBC.

use core::fmt;

/// The largest node id: six bits.
pub const MAX_NODE_ID: u8 = 0x3F;

/// `struct can_frame`'s `can_id` flag of a remote (RTR) frame (`linux/can.h` `CAN_RTR_FLAG`).
pub const CAN_RTR_FLAG: u32 = 0x4000_0000;
/// `can_id` flag of an extended (29-bit) frame (`CAN_EFF_FLAG`); CAN Simple never uses it.
pub const CAN_EFF_FLAG: u32 = 0x8000_0000;
/// `can_id` flag of an error frame (`CAN_ERR_FLAG`).
pub const CAN_ERR_FLAG: u32 = 0x2000_0000;
/// The id bits of a standard frame (`CAN_SFF_MASK`).
pub const CAN_SFF_MASK: u32 = 0x7FF;
/// Size of `struct can_frame`: the bytes SocketCAN's `CAN_RAW` and the userspace bus carry.
pub const RAW_FRAME_LEN: usize = 16;

/// One classic CAN frame, as `struct can_frame` holds it.
#[derive(Clone, Copy, PartialEq, Eq, Default)]
pub struct CanFrame {
    /// The 11-bit identifier (no flags).
    pub id: u16,
    /// A remote (request) frame: no data, `len` is the length asked for.
    pub rtr: bool,
    /// Data length, 0..=8.
    pub len: u8,
    pub data: [u8; 8],
}

impl fmt::Debug for CanFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:03X}#", self.id)?;
        if self.rtr {
            return write!(f, "R{}", self.len);
        }
        for b in self.payload() {
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}

/// Why a frame's bytes are not one this protocol reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameDecodeError {
    /// An extended (29-bit) or error frame: CAN Simple uses standard frames only.
    NotStandard { can_id: u32 },
    /// A length above 8.
    BadLength { len: u8 },
    /// A command id this module does not know.
    UnknownCommand { node_id: u8, cmd_id: u8 },
    /// A known command with a length that is not its own.
    WrongLength {
        cmd: Command,
        len: u8,
        expected: &'static [u8],
    },
    /// A remote frame where data was expected.
    Remote { cmd: Command },
}

impl fmt::Display for FrameDecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::NotStandard { can_id } => {
                write!(f, "can_id {can_id:#010x} is an extended or error frame")
            }
            Self::BadLength { len } => write!(f, "length {len} is above 8"),
            Self::UnknownCommand { node_id, cmd_id } => {
                write!(f, "node {node_id}: unknown command {cmd_id:#04x}")
            }
            Self::WrongLength { cmd, len, expected } => {
                write!(f, "{cmd:?} with {len} data bytes (allowed: {expected:?})")
            }
            Self::Remote { cmd } => write!(f, "{cmd:?} as a remote frame"),
        }
    }
}

impl std::error::Error for FrameDecodeError {}

impl CanFrame {
    /// The frame's data bytes.
    pub fn payload(&self) -> &[u8] {
        if self.rtr {
            &[]
        } else {
            &self.data[..usize::from(self.len.min(8))]
        }
    }

    /// The node the frame is addressed to or sent by.
    pub fn node_id(&self) -> u8 {
        (self.id >> 5) as u8
    }

    /// The command part of the id.
    pub fn cmd_id(&self) -> u8 {
        (self.id & 0x1F) as u8
    }

    /// The 16 bytes of `struct can_frame` (`linux/can.h`): `can_id` in host order, `len`,
    /// three reserved bytes, eight data bytes. SocketCAN and the userspace bus carry exactly
    /// these.
    pub fn to_raw(&self) -> [u8; RAW_FRAME_LEN] {
        let mut raw = [0u8; RAW_FRAME_LEN];
        let mut can_id = u32::from(self.id) & CAN_SFF_MASK;
        if self.rtr {
            can_id |= CAN_RTR_FLAG;
        }
        raw[..4].copy_from_slice(&can_id.to_ne_bytes());
        raw[4] = self.len;
        if !self.rtr {
            raw[8..16].copy_from_slice(&self.data);
        }
        raw
    }

    /// Reads `struct can_frame` bytes; refuses extended and error frames.
    pub fn from_raw(raw: &[u8; RAW_FRAME_LEN]) -> Result<CanFrame, FrameDecodeError> {
        let can_id = u32::from_ne_bytes([raw[0], raw[1], raw[2], raw[3]]);
        if can_id & (CAN_EFF_FLAG | CAN_ERR_FLAG) != 0 {
            return Err(FrameDecodeError::NotStandard { can_id });
        }
        let len = raw[4];
        if len > 8 {
            return Err(FrameDecodeError::BadLength { len });
        }
        let rtr = can_id & CAN_RTR_FLAG != 0;
        let mut data = [0u8; 8];
        if !rtr {
            data[..usize::from(len)].copy_from_slice(&raw[8..8 + usize::from(len)]);
        }
        Ok(CanFrame {
            id: (can_id & CAN_SFF_MASK) as u16,
            rtr,
            len,
            data,
        })
    }

    /// The worst-case number of bits this frame takes on the wire: 47 + 8·n for a standard
    /// data frame, plus the most stuff bits the 34 + 8·n stuffed bits can need (one per four
    /// after the first). A remote frame carries no data bits.
    pub fn worst_case_bits(len: u8, rtr: bool) -> u32 {
        let data_bits = if rtr { 0 } else { 8 * u32::from(len.min(8)) };
        47 + data_bits + (34 + data_bits - 1) / 4
    }
}

/// The command ids this driver uses (the `cmd_id` of the 11-bit id).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Command {
    Heartbeat = 0x01,
    Estop = 0x02,
    SetAxisState = 0x07,
    EncoderEstimates = 0x09,
    SetControllerMode = 0x0B,
    SetInputTorque = 0x0E,
    GetIq = 0x14,
    GetBusVoltageCurrent = 0x17,
    ClearErrors = 0x18,
}

impl Command {
    /// Every command, for tests and tables.
    pub const ALL: [Command; 9] = [
        Command::Heartbeat,
        Command::Estop,
        Command::SetAxisState,
        Command::EncoderEstimates,
        Command::SetControllerMode,
        Command::SetInputTorque,
        Command::GetIq,
        Command::GetBusVoltageCurrent,
        Command::ClearErrors,
    ];

    pub fn from_id(cmd_id: u8) -> Option<Command> {
        Command::ALL.into_iter().find(|c| *c as u8 == cmd_id)
    }

    /// The data lengths a frame of this command may have; [`Message::encode`] uses the
    /// shortest. Clear_Errors is 1 byte in 0.6 (the `identify` flag) and empty in 0.5; both
    /// are read. Set_Axis_State and Set_Input_Torque carry one 4-byte signal: ODrive's own
    /// example (`struct.pack('<I', 8)`) sends 4 bytes, while the 0.6 DBC declares 8, so a
    /// DBC-driven sender (cantools) pads to 8; both are read.
    pub fn lengths(self) -> &'static [u8] {
        match self {
            Command::Estop => &[0],
            Command::ClearErrors => &[0, 1],
            Command::SetAxisState | Command::SetInputTorque => &[4, 8],
            Command::Heartbeat
            | Command::EncoderEstimates
            | Command::SetControllerMode
            | Command::GetIq
            | Command::GetBusVoltageCurrent => &[8],
        }
    }

    /// The 11-bit id of this command for `node_id`.
    pub fn id_for(self, node_id: u8) -> u16 {
        (u16::from(node_id & MAX_NODE_ID) << 5) | self as u16
    }
}

/// ODrive's `AxisState` values used here.
pub mod axis_state {
    pub const UNDEFINED: u32 = 0;
    pub const IDLE: u32 = 1;
    pub const STARTUP_SEQUENCE: u32 = 2;
    pub const FULL_CALIBRATION_SEQUENCE: u32 = 3;
    pub const CLOSED_LOOP_CONTROL: u32 = 8;

    /// The state's firmware name, for messages.
    pub fn name(state: u32) -> &'static str {
        match state {
            UNDEFINED => "UNDEFINED",
            IDLE => "IDLE",
            STARTUP_SEQUENCE => "STARTUP_SEQUENCE",
            FULL_CALIBRATION_SEQUENCE => "FULL_CALIBRATION_SEQUENCE",
            4 => "MOTOR_CALIBRATION",
            6 => "ENCODER_INDEX_SEARCH",
            7 => "ENCODER_OFFSET_CALIBRATION",
            CLOSED_LOOP_CONTROL => "CLOSED_LOOP_CONTROL",
            _ => "OTHER",
        }
    }
}

/// ODrive's `ControlMode` and `InputMode` values used here.
pub mod controller_mode {
    pub const CONTROL_TORQUE: u32 = 1;
    pub const INPUT_PASSTHROUGH: u32 = 1;
}

/// ODrive 0.6 `ODriveError` bits, as the heartbeat's `axis_error` carries them.
pub mod axis_error {
    pub const INITIALIZING: u32 = 0x1;
    pub const SYSTEM_LEVEL: u32 = 0x2;
    pub const TIMING_ERROR: u32 = 0x4;
    pub const MISSING_ESTIMATE: u32 = 0x8;
    pub const BAD_CONFIG: u32 = 0x10;
    pub const DRV_FAULT: u32 = 0x20;
    pub const MISSING_INPUT: u32 = 0x40;
    pub const DC_BUS_OVER_VOLTAGE: u32 = 0x100;
    pub const DC_BUS_UNDER_VOLTAGE: u32 = 0x200;
    pub const DC_BUS_OVER_CURRENT: u32 = 0x400;
    pub const DC_BUS_OVER_REGEN_CURRENT: u32 = 0x800;
    pub const CURRENT_LIMIT_VIOLATION: u32 = 0x1000;
    pub const MOTOR_OVER_TEMP: u32 = 0x2000;
    pub const INVERTER_OVER_TEMP: u32 = 0x4000;
    pub const VELOCITY_LIMIT_VIOLATION: u32 = 0x8000;
    pub const POSITION_LIMIT_VIOLATION: u32 = 0x1_0000;
    pub const WATCHDOG_TIMER_EXPIRED: u32 = 0x100_0000;
    pub const ESTOP_REQUESTED: u32 = 0x200_0000;
    pub const SPINOUT_DETECTED: u32 = 0x400_0000;
    pub const BRAKE_RESISTOR_DISARMED: u32 = 0x800_0000;
    pub const THERMISTOR_DISCONNECTED: u32 = 0x1000_0000;
    pub const CALIBRATION_ERROR: u32 = 0x4000_0000;

    const NAMES: [(u32, &str); 22] = [
        (INITIALIZING, "INITIALIZING"),
        (SYSTEM_LEVEL, "SYSTEM_LEVEL"),
        (TIMING_ERROR, "TIMING_ERROR"),
        (MISSING_ESTIMATE, "MISSING_ESTIMATE"),
        (BAD_CONFIG, "BAD_CONFIG"),
        (DRV_FAULT, "DRV_FAULT"),
        (MISSING_INPUT, "MISSING_INPUT"),
        (DC_BUS_OVER_VOLTAGE, "DC_BUS_OVER_VOLTAGE"),
        (DC_BUS_UNDER_VOLTAGE, "DC_BUS_UNDER_VOLTAGE"),
        (DC_BUS_OVER_CURRENT, "DC_BUS_OVER_CURRENT"),
        (DC_BUS_OVER_REGEN_CURRENT, "DC_BUS_OVER_REGEN_CURRENT"),
        (CURRENT_LIMIT_VIOLATION, "CURRENT_LIMIT_VIOLATION"),
        (MOTOR_OVER_TEMP, "MOTOR_OVER_TEMP"),
        (INVERTER_OVER_TEMP, "INVERTER_OVER_TEMP"),
        (VELOCITY_LIMIT_VIOLATION, "VELOCITY_LIMIT_VIOLATION"),
        (POSITION_LIMIT_VIOLATION, "POSITION_LIMIT_VIOLATION"),
        (WATCHDOG_TIMER_EXPIRED, "WATCHDOG_TIMER_EXPIRED"),
        (ESTOP_REQUESTED, "ESTOP_REQUESTED"),
        (SPINOUT_DETECTED, "SPINOUT_DETECTED"),
        (BRAKE_RESISTOR_DISARMED, "BRAKE_RESISTOR_DISARMED"),
        (THERMISTOR_DISCONNECTED, "THERMISTOR_DISCONNECTED"),
        (CALIBRATION_ERROR, "CALIBRATION_ERROR"),
    ];

    /// The firmware names of the bits set in `error`, `|`-separated (for messages; allocates).
    pub fn names(error: u32) -> String {
        let mut out: Vec<&str> = NAMES
            .iter()
            .filter(|(bit, _)| error & bit != 0)
            .map(|(_, name)| *name)
            .collect();
        let known = NAMES.iter().fold(0, |acc, (bit, _)| acc | bit);
        let unknown = error & !known;
        let unknown_text = format!("{unknown:#x}");
        if unknown != 0 {
            out.push(&unknown_text);
        }
        if out.is_empty() {
            "none".to_owned()
        } else {
            out.join("|")
        }
    }
}

/// A CAN Simple message with its payload decoded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Message {
    /// Cyclic from the axis (`heartbeat_rate_ms`, 100 ms by default).
    Heartbeat {
        axis_error: u32,
        axis_state: u32,
        procedure_result: u8,
        trajectory_done: bool,
    },
    /// Latches `ESTOP_REQUESTED` and idles the axis.
    Estop,
    SetAxisState {
        requested_state: u32,
    },
    /// Cyclic from the axis (`encoder_rate_ms`): motor position in turns, velocity in turns/s.
    EncoderEstimates {
        pos_turns: f32,
        vel_turns_s: f32,
    },
    SetControllerMode {
        control_mode: u32,
        input_mode: u32,
    },
    /// Motor torque, N·m at the motor shaft.
    SetInputTorque {
        torque_nm: f32,
    },
    /// The answer to a Get_Iq request: the current controller's setpoint and measurement, A.
    Iq {
        setpoint_a: f32,
        measured_a: f32,
    },
    /// The answer to a Get_Bus_Voltage_Current request.
    BusVoltageCurrent {
        voltage_v: f32,
        current_a: f32,
    },
    /// Clears the latched errors (and, in 0.6, `identify` blinks the LED).
    ClearErrors {
        identify: bool,
    },
}

fn f32_at(data: &[u8; 8], at: usize) -> f32 {
    f32::from_le_bytes([data[at], data[at + 1], data[at + 2], data[at + 3]])
}

fn u32_at(data: &[u8; 8], at: usize) -> u32 {
    u32::from_le_bytes([data[at], data[at + 1], data[at + 2], data[at + 3]])
}

impl Message {
    pub fn command(&self) -> Command {
        match self {
            Message::Heartbeat { .. } => Command::Heartbeat,
            Message::Estop => Command::Estop,
            Message::SetAxisState { .. } => Command::SetAxisState,
            Message::EncoderEstimates { .. } => Command::EncoderEstimates,
            Message::SetControllerMode { .. } => Command::SetControllerMode,
            Message::SetInputTorque { .. } => Command::SetInputTorque,
            Message::Iq { .. } => Command::GetIq,
            Message::BusVoltageCurrent { .. } => Command::GetBusVoltageCurrent,
            Message::ClearErrors { .. } => Command::ClearErrors,
        }
    }

    /// The frame that carries this message to or from `node_id`.
    pub fn encode(&self, node_id: u8) -> CanFrame {
        let mut data = [0u8; 8];
        let mut put = |at: usize, bytes: [u8; 4]| data[at..at + 4].copy_from_slice(&bytes);
        let len = match *self {
            Message::Heartbeat {
                axis_error,
                axis_state,
                procedure_result,
                trajectory_done,
            } => {
                put(0, axis_error.to_le_bytes());
                data[4] = axis_state as u8;
                data[5] = procedure_result;
                data[6] = u8::from(trajectory_done);
                8
            }
            Message::Estop => 0,
            Message::SetAxisState { requested_state } => {
                put(0, requested_state.to_le_bytes());
                4
            }
            Message::EncoderEstimates {
                pos_turns: first,
                vel_turns_s: second,
            }
            | Message::Iq {
                setpoint_a: first,
                measured_a: second,
            }
            | Message::BusVoltageCurrent {
                voltage_v: first,
                current_a: second,
            } => {
                put(0, first.to_le_bytes());
                put(4, second.to_le_bytes());
                8
            }
            Message::SetControllerMode {
                control_mode,
                input_mode,
            } => {
                put(0, control_mode.to_le_bytes());
                put(4, input_mode.to_le_bytes());
                8
            }
            Message::SetInputTorque { torque_nm } => {
                put(0, torque_nm.to_le_bytes());
                4
            }
            Message::ClearErrors { identify } => {
                data[0] = u8::from(identify);
                1
            }
        };
        CanFrame {
            id: self.command().id_for(node_id),
            rtr: false,
            len,
            data,
        }
    }

    /// The node and message a data frame carries. Remote frames are requests: see
    /// [`request`] and [`CanFrame::rtr`].
    pub fn decode(frame: &CanFrame) -> Result<(u8, Message), FrameDecodeError> {
        let node_id = frame.node_id();
        let cmd = Command::from_id(frame.cmd_id()).ok_or(FrameDecodeError::UnknownCommand {
            node_id,
            cmd_id: frame.cmd_id(),
        })?;
        if frame.rtr {
            return Err(FrameDecodeError::Remote { cmd });
        }
        if !cmd.lengths().contains(&frame.len) {
            return Err(FrameDecodeError::WrongLength {
                cmd,
                len: frame.len,
                expected: cmd.lengths(),
            });
        }
        let d = &frame.data;
        let message = match cmd {
            Command::Heartbeat => Message::Heartbeat {
                axis_error: u32_at(d, 0),
                axis_state: u32::from(d[4]),
                procedure_result: d[5],
                trajectory_done: d[6] & 1 != 0,
            },
            Command::Estop => Message::Estop,
            Command::SetAxisState => Message::SetAxisState {
                requested_state: u32_at(d, 0),
            },
            Command::EncoderEstimates => Message::EncoderEstimates {
                pos_turns: f32_at(d, 0),
                vel_turns_s: f32_at(d, 4),
            },
            Command::SetControllerMode => Message::SetControllerMode {
                control_mode: u32_at(d, 0),
                input_mode: u32_at(d, 4),
            },
            Command::SetInputTorque => Message::SetInputTorque {
                torque_nm: f32_at(d, 0),
            },
            Command::GetIq => Message::Iq {
                setpoint_a: f32_at(d, 0),
                measured_a: f32_at(d, 4),
            },
            Command::GetBusVoltageCurrent => Message::BusVoltageCurrent {
                voltage_v: f32_at(d, 0),
                current_a: f32_at(d, 4),
            },
            Command::ClearErrors => Message::ClearErrors {
                identify: frame.len == 1 && d[0] & 1 != 0,
            },
        };
        Ok((node_id, message))
    }
}

/// A remote frame asking `node_id` for `cmd` (Get_Iq, Get_Bus_Voltage_Current, or a cyclic
/// message on demand). Every frame addressed to a node feeds its watchdog, requests too.
pub fn request(node_id: u8, cmd: Command) -> CanFrame {
    CanFrame {
        id: cmd.id_for(node_id),
        rtr: true,
        len: cmd.lengths()[cmd.lengths().len() - 1],
        data: [0; 8],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn the_documented_id_example() {
        // docs/can-protocol.md: node 1, command 0x0C is id 0x2C.
        assert_eq!((1u16 << 5) | 0x0C, 0x2C);
        assert_eq!(Command::SetInputTorque.id_for(1), 0x2E);
        assert_eq!(Command::Heartbeat.id_for(0x3F), 0x7E1);
    }

    #[test]
    fn worst_case_bits_match_the_standard_frame_arithmetic() {
        assert_eq!(CanFrame::worst_case_bits(8, false), 135);
        assert_eq!(CanFrame::worst_case_bits(4, false), 95);
        assert_eq!(CanFrame::worst_case_bits(0, false), 55);
        assert_eq!(CanFrame::worst_case_bits(8, true), 55);
    }

    #[test]
    fn extended_and_oversized_frames_are_refused() {
        let mut raw = Message::Estop.encode(3).to_raw();
        raw[..4].copy_from_slice(&(0x123u32 | CAN_EFF_FLAG).to_ne_bytes());
        assert!(matches!(
            CanFrame::from_raw(&raw),
            Err(FrameDecodeError::NotStandard { .. })
        ));
        let mut raw = Message::Estop.encode(3).to_raw();
        raw[4] = 9;
        assert_eq!(
            CanFrame::from_raw(&raw),
            Err(FrameDecodeError::BadLength { len: 9 })
        );
    }

    fn any_message() -> impl Strategy<Value = Message> {
        let f = any::<f32>().prop_filter("finite", |v| v.is_finite());
        prop_oneof![
            (any::<u32>(), 0u32..256, any::<u8>(), any::<bool>()).prop_map(|(e, s, p, t)| {
                Message::Heartbeat {
                    axis_error: e,
                    axis_state: s,
                    procedure_result: p,
                    trajectory_done: t,
                }
            }),
            Just(Message::Estop),
            any::<u32>().prop_map(|s| Message::SetAxisState { requested_state: s }),
            (f.clone(), f.clone()).prop_map(|(p, v)| Message::EncoderEstimates {
                pos_turns: p,
                vel_turns_s: v
            }),
            (any::<u32>(), any::<u32>()).prop_map(|(c, i)| Message::SetControllerMode {
                control_mode: c,
                input_mode: i
            }),
            f.clone()
                .prop_map(|t| Message::SetInputTorque { torque_nm: t }),
            (f.clone(), f.clone()).prop_map(|(s, m)| Message::Iq {
                setpoint_a: s,
                measured_a: m
            }),
            (f.clone(), f).prop_map(|(v, c)| Message::BusVoltageCurrent {
                voltage_v: v,
                current_a: c
            }),
            any::<bool>().prop_map(|i| Message::ClearErrors { identify: i }),
        ]
    }

    proptest! {
        #[test]
        fn every_message_survives_the_raw_bytes(node in 0u8..=MAX_NODE_ID, m in any_message()) {
            let frame = m.encode(node);
            let back = CanFrame::from_raw(&frame.to_raw()).unwrap();
            prop_assert_eq!(back, frame);
            prop_assert_eq!(Message::decode(&back).unwrap(), (node, m));
        }

        #[test]
        fn any_sixteen_bytes_decode_or_fail_without_panicking(raw in any::<[u8; 16]>()) {
            if let Ok(frame) = CanFrame::from_raw(&raw) {
                let _ = Message::decode(&frame);
            }
        }
    }
}
