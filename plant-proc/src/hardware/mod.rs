//! Emulated hardware (`balance-plant --mode hardware`): the true plant behind two ODrive axes
//! on the userspace CAN bus and an IIO IMU, so that the real `balance-odrive` driver process
//! can be run, and tested, on a machine without CAN or an IMU.
//!
//! The emulator never uses iceoryx2: it talks CAN Simple frames on a Unix datagram socket
//! and writes an IIO device tree and its buffer, exactly the interfaces the driver has on a
//! robot. Its imperfections are deliberate and listed in the README ("Emulated hardware").

pub mod config;
pub mod emulator;
pub mod iio;
pub mod imu;
pub mod odrive;
pub mod truth_log;
