//! Pure control math for a two-wheeled self-balancing robot: the Euler-Lagrange model, a
//! fixed-step RK4 integrator, and the three controllers (AHSMC, HSMC, LQR) with their gain
//! checks and designer.
//!
//! What this crate must never do: allocate, perform I/O, panic or return NaN from a per-step
//! function. Constructors validate and return typed errors; after construction every `step`
//! is total: a non-finite input yields zero current and a flag, so a caller can hand the output
//! straight to a motor. It is `no_std` so that this promise is checked by the compiler rather
//! than by review: `.ci/run` builds it without features for the host and for
//! `thumbv7em-none-eabihf`, a target that has no std to fall back on. The optional `config` feature adds TOML loaders for the robot and gains
//! files; only binaries enable it, and no step function depends on it.
#![cfg_attr(not(any(test, feature = "std")), no_std)]
#![forbid(unsafe_code)]
// Construction errors carry the zero-dynamics roots that explain them; they are returned once, at
// start-up, and a no_std crate has no Box to shrink them with.
#![allow(clippy::result_large_err)]
// Equations index several arrays with one subscript (c_ij, w_j, z_j); iterators would hide that.
#![allow(clippy::needless_range_loop)]

pub mod ahsmc;
pub mod controller;
pub mod gains;
pub mod hsmc;
pub mod integrator;
pub mod lqr;
pub mod model;
pub mod rbf;
pub mod reference;
pub mod riccati;
pub mod robot;
pub mod select;
pub mod shaping;
pub mod time;

#[cfg(feature = "config")]
pub mod config;

pub use controller::{ControlOutput, Controller, Diagnostics, Wheel, WheelCurrents};
pub use model::{GeneralizedForce, State};
pub use reference::{Reference, Trajectory};
pub use robot::RobotParams;
pub use select::{AnyController, ControllerKind};
