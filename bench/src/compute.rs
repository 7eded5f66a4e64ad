//! In-process timings for the scaling section: the AHSMC step against its RBF width (the
//! cost that grows with the network), and the offline simulator's closed loop (the ceiling
//! lockstep over IPC is compared with).

use std::hint::black_box;
use std::path::Path;
use std::time::Instant;

use balance_control::ahsmc::Ahsmc;
use balance_control::gains::{AhsmcGains, GainSet, RbfLayout};
use balance_control::hsmc::SurfacePolicy;
use balance_control::{AnyController, Controller, ControllerKind, Reference, RobotParams};
use balance_plant::closed_loop::run;
use balance_plant::scenario::Scenario;

/// The state every step timing feeds the controller (here and in the criterion benchmark):
/// near upright with every component non-zero, so that no branch is trivially skipped.
pub const STATE: [f64; 6] = [0.31, 0.12, 0.021, -0.07, 0.013, 0.2];

/// The reference every step timing feeds the controller: a target ahead and a turning ψ with
/// non-zero derivatives, so that the feed-forward terms are computed too.
pub fn reference() -> Reference {
    Reference {
        x_d: 1.0,
        psi_d: 0.05,
        psi_d_dot: 0.3,
        psi_d_ddot: -1.9,
        ..Reference::ZERO
    }
}

/// Median over `batches` batches of the mean step time, ns, each batch about `batch_ms` long.
fn time_steps<C: Controller>(controller: &mut C, batches: usize, batch_ms: f64) -> f64 {
    let r = reference();
    let mut step = || {
        black_box(controller.step(black_box(&STATE), black_box(&r), black_box(1e-3)));
    };
    // Warm-up, and a first estimate to size the batches.
    let start = Instant::now();
    let mut n = 0u64;
    while start.elapsed().as_secs_f64() < 0.02 {
        step();
        n += 1;
    }
    let estimate_ns = start.elapsed().as_nanos() as f64 / n as f64;
    let per_batch = ((batch_ms * 1e6 / estimate_ns) as u64).max(10);
    let mut means: Vec<f64> = (0..batches.max(1))
        .map(|_| {
            let start = Instant::now();
            for _ in 0..per_batch {
                step();
            }
            start.elapsed().as_nanos() as f64 / per_batch as f64
        })
        .collect();
    means.sort_by(f64::total_cmp);
    means[means.len() / 2]
}

/// AHSMC with the default gains and `nodes` RBF nodes on the default grid; the criterion
/// benchmark and the suite's scaling rows build it the same way.
pub fn ahsmc<const CAP: usize>(nodes: usize) -> Result<Ahsmc<CAP>, String> {
    let gains = AhsmcGains {
        rbf: RbfLayout {
            nodes,
            ..RbfLayout::DEFAULT
        },
        ..AhsmcGains::DEFAULT
    };
    Ahsmc::<CAP>::new(
        RobotParams::default(),
        gains,
        20.0,
        SurfacePolicy::RequireStable,
    )
    .map_err(|e| format!("AHSMC with {nodes} nodes: {e:?}"))
}

/// One RBF width's step time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RbfTiming {
    /// Nodes l.
    pub nodes: usize,
    /// Median step time, ns.
    pub step_ns: f64,
}

/// The AHSMC step time at l = 15, 64, 256 and 1024 nodes (the capacity equals the width, as
/// the daemon would build it).
pub fn rbf_scaling(batches: usize, batch_ms: f64) -> Result<Vec<RbfTiming>, String> {
    fn at_width<const L: usize>(batches: usize, batch_ms: f64) -> Result<RbfTiming, String> {
        Ok(RbfTiming {
            nodes: L,
            step_ns: time_steps(&mut ahsmc::<L>(L)?, batches, batch_ms),
        })
    }
    Ok(vec![
        at_width::<15>(batches, batch_ms)?,
        at_width::<64>(batches, batch_ms)?,
        at_width::<256>(batches, batch_ms)?,
        at_width::<1024>(batches, batch_ms)?,
    ])
}

/// Least-squares line through (nodes, step ns): (ns per node, ns at zero nodes).
pub fn linear_fit(timings: &[RbfTiming]) -> (f64, f64) {
    let n = timings.len() as f64;
    let mx = timings.iter().map(|t| t.nodes as f64).sum::<f64>() / n;
    let my = timings.iter().map(|t| t.step_ns).sum::<f64>() / n;
    let sxy: f64 = timings
        .iter()
        .map(|t| (t.nodes as f64 - mx) * (t.step_ns - my))
        .sum();
    let sxx: f64 = timings.iter().map(|t| (t.nodes as f64 - mx).powi(2)).sum();
    let slope = if sxx > 0.0 { sxy / sxx } else { 0.0 };
    (slope, my - slope * mx)
}

/// The offline closed loop (plant and AHSMC in one process, no files) on the scenario at
/// `path`: (cycles, seconds).
pub fn in_process_loop(path: &Path) -> Result<(u64, f64), String> {
    let scenario = Scenario::load(path).map_err(|e| e.to_string())?;
    let robot = RobotParams::default();
    let mut controller = AnyController::build(ControllerKind::Ahsmc, robot, &GainSet::DEFAULT)
        .map_err(|e| e.to_string())?;
    let start = Instant::now();
    let outcome = run(&scenario, &robot, &mut controller).map_err(|e| e.to_string())?;
    let seconds = start.elapsed().as_secs_f64();
    Ok((outcome.records.len() as u64, seconds))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fit_recovers_a_line() {
        let timings: Vec<RbfTiming> = [15usize, 64, 256, 1024]
            .iter()
            .map(|&nodes| RbfTiming {
                nodes,
                step_ns: 300.0 + 25.0 * nodes as f64,
            })
            .collect();
        let (slope, intercept) = linear_fit(&timings);
        assert!((slope - 25.0).abs() < 1e-9);
        assert!((intercept - 300.0).abs() < 1e-6);
    }
}
