//! `balance-bench`: measurements of the balanced stack and the figures that show them.
//!
//! - [`plot`] and [`hist`]: the closed-loop trajectory figure, HdrHistogram interval logs
//!   (read and written) and percentile-distribution charts; `balance-report` draws a demo
//!   run's figures with them and the latency suite its chart.
//! - [`estimate`]: a run on emulated hardware, balance-odrive's estimate joined with the
//!   emulator's truth on CLOCK_MONOTONIC, its error and the figure that draws both.
//! - The latency suite (`balance-bench latency`): floors measured in the same run (timer,
//!   cyclictest, iceoryx2 and Unix-socket ping-pong), the product itself (`balanced` +
//!   `balance-plant` as separate processes, once per wait strategy, and the event row again
//!   without `--record`, with CSV and with MCAP for what recording costs; served by the Rust and by the Python
//!   driver for what Python costs), ratios, scaling,
//!   and the goals, written to a Markdown report beside one interval log per row: [`suite`] measures
//!   into [`results`], [`report`] writes from it (neither imports the other).
//! - The hardware chain row of the suite ([`chain`]): `balanced` + `balance-odrive` + the
//!   emulated ODrive axes and IIO IMU, timed from the IMU sample to the torque frame.
//! - The fleet row ([`fleet`]): the zenoh bridge's latency from the daemon's stamp to a
//!   subscriber, its CPU, and the control loop with the relay on against off.
//! - The simulator at its limit (`balance-bench simulator`, [`simulator`]): steps per second
//!   against the cost floor, settled against transient, the fast plant mode's error, sweep grids.
//! - `benches/`: criterion step times of the controllers and the simulator.
//!
//! Everything here is a measurement harness, not product code: it may allocate, log and
//! spawn freely, but every process it starts is time-bounded and killed when the suite ends
//! (and by the kernel if the suite dies first), and no SCHED_FIFO thread of it outlives its
//! row.

pub mod chain;
pub mod compute;
pub mod estimate;
pub mod fleet;
pub mod hist;
pub mod machine;
pub mod pingpong;
pub mod plot;
pub mod procs;
pub mod product;
#[cfg(test)]
mod record_fixture;
pub mod report;
pub mod results;
pub mod simulator;
pub mod suite;
pub mod timer;
