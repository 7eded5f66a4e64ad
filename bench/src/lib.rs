//! `balance-bench`: measurements of the balanced stack and the figures that show them.
//!
//! - [`plot`] and [`hist`]: the closed-loop trajectory figure, HdrHistogram interval logs
//!   (read and written) and percentile-distribution charts; `balance-report` draws a demo
//!   run's figures with them and the latency suite its chart.
//! - `benches/`: criterion step times of the controllers and the simulator.
//!
//! Everything here is a measurement harness, not product code: it may allocate, log and
//! spawn freely, but every process it starts is time-bounded and killed when the suite ends
//! (and by the kernel if the suite dies first), and no SCHED_FIFO thread of it outlives its
//! row.

pub mod hist;
pub mod plot;
