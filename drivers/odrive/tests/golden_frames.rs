//! Golden frames: CAN Simple frames whose bytes come from outside this crate, each decoded to
//! the message it carries and that message encoded back to exactly those bytes.
//!
//! Where the bytes come from, by kind (`Source`):
//!
//! - `Docs`: ODrive's documentation. The CAN Protocol page gives one worked id,
//!   node 0x01 with command 0x0C is 0x2C (`docs/can-protocol.rst` of odriverobotics/ODrive,
//!   the same example on docs.odriverobotics.com/v/latest/manual/can-protocol.html). The
//!   CAN guide's example script, odriverobotics/ODriveResources `examples/can_simple.py`
//!   (commit 1cf1b35, MIT), fixes the payload layout of Set_Axis_State
//!   (`struct.pack('<I', 8)`, four bytes), Heartbeat (`struct.unpack('<IBBB', data[:7])`) and
//!   Get_Encoder_Estimates (`'<ff'`); the bytes of the first follow from the format alone.
//! - `Captured`: frames a real ODrive (firmware 0.5, axis 1 at node 63) put on the bus, printed by
//!   `candump` in ODrive's forum ("CAN Interface Available for Testing", post 83,
//!   discourse.odriverobotics.com/t/can-interface-available-for-testing/1448/83). The
//!   fields they use sit where 0.6 puts them; the bytes 0.5 used for flags are zero there.
//! - `Dbc`: no byte example exists in the docs for the message, so the bytes are derived by
//!   hand from the signal table of ODrive's `odrive-cansimple-0.6.10.dbc` (every signal
//!   little-endian, `@1`; factor 1, offset 0; `SIG_VALTYPE_ … : 1` marks an IEEE-754 f32).
//!   Each such frame carries its derivation. `tests/tests/odrive_codec.rs` then checks the
//!   whole codec against cantools reading that DBC.
//!
//! f32 bit patterns used below: 1.5 = 0x3FC0_0000, -2.0 = 0xC000_0000, 0.25 = 0x3E80_0000,
//! -0.1 = 0xBDCC_CCCD (rounded to nearest), 2.5 = 0x4020_0000, -0.5 = 0xBF00_0000,
//! 24.0 = 0x41C0_0000; little-endian puts the low byte first.

use balance_odrive::can_simple::{
    axis_error, axis_state, controller_mode, request, CanFrame, Command, Message, CAN_RTR_FLAG,
};

#[derive(Debug, Clone, Copy)]
enum Source {
    Docs,
    Captured,
    Dbc,
}

struct Golden {
    source: Source,
    /// What the bytes are and, for `Dbc`, how they follow from the signal table.
    why: &'static str,
    id: u16,
    data: &'static [u8],
    node: u8,
    message: Message,
}

fn frame(id: u16, data: &[u8]) -> CanFrame {
    let mut bytes = [0u8; 8];
    bytes[..data.len()].copy_from_slice(data);
    CanFrame {
        id,
        rtr: false,
        len: data.len() as u8,
        data: bytes,
    }
}

/// One golden frame per message and then some; every command of [`Command::ALL`] has one.
const GOLDENS: &[Golden] = &[
    // Heartbeat 0x001: Axis_Error 0|32, Axis_State 32|8, Procedure_Result 40|8,
    // Trajectory_Done_Flag 48|1; byte 7 unused.
    Golden {
        source: Source::Captured,
        why: "candump `001 [8] 00 00 00 00 01 00 00 00`: node 0, no error, IDLE",
        id: 0x001,
        data: &[0x00, 0x00, 0x00, 0x00, 0x01, 0x00, 0x00, 0x00],
        node: 0,
        message: Message::Heartbeat {
            axis_error: 0,
            axis_state: axis_state::IDLE,
            procedure_result: 0,
            trajectory_done: false,
        },
    },
    Golden {
        source: Source::Captured,
        why: "candump `7E1 [8] 00 00 00 00 08 00 00 00`: node 63 (0x3F << 5 | 1 = 0x7E1), \
                  CLOSED_LOOP_CONTROL",
        id: 0x7E1,
        data: &[0x00, 0x00, 0x00, 0x00, 0x08, 0x00, 0x00, 0x00],
        node: 63,
        message: Message::Heartbeat {
            axis_error: 0,
            axis_state: axis_state::CLOSED_LOOP_CONTROL,
            procedure_result: 0,
            trajectory_done: false,
        },
    },
    Golden {
        source: Source::Dbc,
        why: "node 3: id 3 << 5 | 0x01 = 0x061. Axis_Error = ESTOP_REQUESTED 0x0200_0000 \
                  LE in bytes 0..4 = 00 00 00 02; Axis_State (bit 32 = byte 4) IDLE = 01; \
                  Procedure_Result (byte 5) 3 = DISARMED = 03; Trajectory_Done_Flag bit 48 = \
                  bit 0 of byte 6 = 01; byte 7 = 00",
        id: 0x061,
        data: &[0x00, 0x00, 0x00, 0x02, 0x01, 0x03, 0x01, 0x00],
        node: 3,
        message: Message::Heartbeat {
            axis_error: axis_error::ESTOP_REQUESTED,
            axis_state: axis_state::IDLE,
            procedure_result: 3,
            trajectory_done: true,
        },
    },
    // Estop 0x002: `BO_ 2 Axis0_Estop: 0 Master`, no signals.
    Golden {
        source: Source::Dbc,
        why: "node 2: id 2 << 5 | 0x02 = 0x042, DLC 0",
        id: 0x042,
        data: &[],
        node: 2,
        message: Message::Estop,
    },
    // Set_Axis_State 0x007: Axis_Requested_State 0|32 unsigned.
    Golden {
        source: Source::Docs,
        why: "can_simple.py: id node_id << 5 | 0x07 with node 0, data struct.pack('<I', 8) \
                  = 08 00 00 00 (CLOSED_LOOP_CONTROL)",
        id: 0x007,
        data: &[0x08, 0x00, 0x00, 0x00],
        node: 0,
        message: Message::SetAxisState {
            requested_state: axis_state::CLOSED_LOOP_CONTROL,
        },
    },
    Golden {
        source: Source::Dbc,
        why: "node 1: id 0x020 | 0x07 = 0x027; IDLE = 1 as u32 LE = 01 00 00 00",
        id: 0x027,
        data: &[0x01, 0x00, 0x00, 0x00],
        node: 1,
        message: Message::SetAxisState {
            requested_state: axis_state::IDLE,
        },
    },
    // Get_Encoder_Estimates 0x009: Pos_Estimate 0|32 f32, Vel_Estimate 32|32 f32.
    Golden {
        source: Source::Dbc,
        why: "node 1: id 0x029. Pos 1.5 turns = 0x3FC0_0000 -> 00 00 C0 3F; vel -2.0 \
                  turns/s = 0xC000_0000 -> 00 00 00 C0",
        id: 0x029,
        data: &[0x00, 0x00, 0xC0, 0x3F, 0x00, 0x00, 0x00, 0xC0],
        node: 1,
        message: Message::EncoderEstimates {
            pos_turns: 1.5,
            vel_turns_s: -2.0,
        },
    },
    // Set_Controller_Mode 0x00B: Control_Mode 0|32, Input_Mode 32|32, unsigned.
    Golden {
        source: Source::Dbc,
        why: "node 1: id 0x02B. Control_Mode TORQUE_CONTROL = 1 -> 01 00 00 00; \
                  Input_Mode PASSTHROUGH = 1 -> 01 00 00 00",
        id: 0x02B,
        data: &[0x01, 0x00, 0x00, 0x00, 0x01, 0x00, 0x00, 0x00],
        node: 1,
        message: Message::SetControllerMode {
            control_mode: controller_mode::CONTROL_TORQUE,
            input_mode: controller_mode::INPUT_PASSTHROUGH,
        },
    },
    // Set_Input_Torque 0x00E: Input_Torque 0|32 f32. Four bytes, as the docs' example
    // sends Set_Axis_State's single 32-bit signal (the DBC's 8-byte form is below).
    Golden {
        source: Source::Dbc,
        why: "node 1: id 0x02E. 0.25 N·m = 0x3E80_0000 -> 00 00 80 3E",
        id: 0x02E,
        data: &[0x00, 0x00, 0x80, 0x3E],
        node: 1,
        message: Message::SetInputTorque { torque_nm: 0.25 },
    },
    Golden {
        source: Source::Dbc,
        why: "node 0: id 0x00E. -0.1 N·m = 0xBDCC_CCCD -> CD CC CC BD (all mantissa \
                  bits set: a byte-order or rounding slip shows)",
        id: 0x00E,
        data: &[0xCD, 0xCC, 0xCC, 0xBD],
        node: 0,
        message: Message::SetInputTorque { torque_nm: -0.1 },
    },
    // Get_Iq 0x014: Iq_Setpoint 0|32 f32, Iq_Measured 32|32 f32.
    Golden {
        source: Source::Dbc,
        why: "node 0: id 0x014. Setpoint 2.5 A = 0x4020_0000 -> 00 00 20 40; measured \
                  -0.5 A = 0xBF00_0000 -> 00 00 00 BF",
        id: 0x014,
        data: &[0x00, 0x00, 0x20, 0x40, 0x00, 0x00, 0x00, 0xBF],
        node: 0,
        message: Message::Iq {
            setpoint_a: 2.5,
            measured_a: -0.5,
        },
    },
    // Get_Bus_Voltage_Current 0x017: Bus_Voltage 0|32 f32, Bus_Current 32|32 f32.
    Golden {
        source: Source::Captured,
        why: "candump `7F7 [8] 33 F5 42 41 00 00 00 00`, the answer to `cansend can0 \
                  7f7#R`: node 63, 12.1849 V (the post decodes 12.184863090515137); 0.5 sent \
                  no current, its zero bytes read as 0.0 A",
        id: 0x7F7,
        data: &[0x33, 0xF5, 0x42, 0x41, 0x00, 0x00, 0x00, 0x00],
        node: 63,
        message: Message::BusVoltageCurrent {
            voltage_v: f32::from_bits(0x4142_F533),
            current_a: 0.0,
        },
    },
    Golden {
        source: Source::Dbc,
        why: "node 1: id 0x037. 24.0 V = 0x41C0_0000 -> 00 00 C0 41; 1.5 A = 0x3FC0_0000 \
                  -> 00 00 C0 3F",
        id: 0x037,
        data: &[0x00, 0x00, 0xC0, 0x41, 0x00, 0x00, 0xC0, 0x3F],
        node: 1,
        message: Message::BusVoltageCurrent {
            voltage_v: 24.0,
            current_a: 1.5,
        },
    },
    // Clear_Errors 0x018: `BO_ 24 Axis0_Clear_Errors: 1`, Identify 0|8 unsigned.
    Golden {
        source: Source::Dbc,
        why: "node 1: id 0x038, DLC 1, Identify 0 -> 00",
        id: 0x038,
        data: &[0x00],
        node: 1,
        message: Message::ClearErrors { identify: false },
    },
    Golden {
        source: Source::Dbc,
        why: "node 1: id 0x038, DLC 1, Identify 1 (blink the LED) -> 01",
        id: 0x038,
        data: &[0x01],
        node: 1,
        message: Message::ClearErrors { identify: true },
    },
];

#[test]
fn every_golden_frame_decodes_to_its_message_and_back_to_its_bytes() {
    for g in GOLDENS {
        let golden = frame(g.id, g.data);
        assert_eq!(
            Message::decode(&golden),
            Ok((g.node, g.message)),
            "{:?} {golden:?} ({})",
            g.source,
            g.why
        );
        assert_eq!(
            g.message.encode(g.node),
            golden,
            "{:?} {:?} ({})",
            g.source,
            g.message,
            g.why
        );
        // The same bytes survive `struct can_frame`, which both buses carry.
        assert_eq!(CanFrame::from_raw(&golden.to_raw()), Ok(golden));
    }
}

#[test]
fn every_command_has_a_golden_frame() {
    for cmd in Command::ALL {
        assert!(
            GOLDENS.iter().any(|g| g.message.command() == cmd),
            "{cmd:?} has no golden frame"
        );
    }
}

#[test]
fn the_documented_id_example() {
    // "an Axis ID of 0x01 with a command of 0x0C would be result in a message ID 0x2C".
    // 0x0C (Set_Input_Pos) is no message of this codec; the id arithmetic is.
    let f = frame(0x2C, &[]);
    assert_eq!((f.node_id(), f.cmd_id()), (0x01, 0x0C));
    assert_eq!(Command::SetAxisState.id_for(0x01), 0x01 << 5 | 0x07);
}

#[test]
fn the_captured_voltage_is_the_one_the_forum_post_decoded() {
    let Message::BusVoltageCurrent { voltage_v, .. } = GOLDENS
        .iter()
        .find(|g| g.id == 0x7F7)
        .expect("the captured Get_Bus_Voltage_Current")
        .message
    else {
        unreachable!()
    };
    assert_eq!(f64::from(voltage_v), 12.184863090515137);
}

#[test]
fn the_captured_request_is_a_remote_frame_with_the_answers_id() {
    // `cansend can0 7f7#R`: a remote frame with the id of the message it asks for.
    let req = request(63, Command::GetBusVoltageCurrent);
    assert_eq!((req.id, req.rtr), (0x7F7, true));
    assert!(req.payload().is_empty());
    let can_id = u32::from_ne_bytes(req.to_raw()[..4].try_into().unwrap());
    assert_eq!(can_id, 0x7F7 | CAN_RTR_FLAG);
}

#[test]
fn the_dbc_lengths_of_one_signal_commands_and_the_0_5_clear_errors_are_read() {
    // The 0.6 DBC declares 8 bytes for Set_Axis_State and Set_Input_Torque
    // (`BO_ 7 Axis0_Set_Axis_State: 8`, `BO_ 14 Axis0_Set_Input_Torque: 8`), so cantools
    // pads their 4-byte signal with 4 zero bytes; the encoder sends 4, both are read.
    assert_eq!(
        Message::decode(&frame(0x007, &[0x08, 0, 0, 0, 0, 0, 0, 0])),
        Ok((
            0,
            Message::SetAxisState {
                requested_state: axis_state::CLOSED_LOOP_CONTROL
            }
        ))
    );
    assert_eq!(
        Message::decode(&frame(0x02E, &[0x00, 0x00, 0x80, 0x3E, 0, 0, 0, 0])),
        Ok((1, Message::SetInputTorque { torque_nm: 0.25 }))
    );
    // Firmware 0.5's Clear_Errors has no data (docs/figures/can-protocol.csv: signals "-").
    assert_eq!(
        Message::decode(&frame(0x038, &[])),
        Ok((1, Message::ClearErrors { identify: false }))
    );
}
