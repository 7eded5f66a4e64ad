//! `balance-report`: the figures of one closed-loop run: DIR/trajectory.png from the plant's
//! trajectory CSV and DIR/latency.png from the daemon's `--hlog` interval log.

use std::path::PathBuf;
use std::process::ExitCode;

use balance_bench::hist::read_interval_log;
use balance_bench::plot::{plot_percentiles, plot_trajectory, Series};
use balanced::stats::Stage;
use clap::Parser;

#[derive(Parser, Debug)]
#[command(
    name = "balance-report",
    version,
    about = "Trajectory and latency figures of a closed-loop run"
)]
struct Args {
    /// The plant's trajectory CSV (`balance-plant --out`, or `balance-sim run`'s).
    #[arg(long, value_name = "CSV")]
    trajectory: PathBuf,
    /// The daemon's interval log (`balanced --hlog`).
    #[arg(long, value_name = "FILE")]
    hlog: PathBuf,
    /// Where trajectory.png and latency.png go (created if missing).
    #[arg(long, value_name = "DIR")]
    out_dir: PathBuf,
    /// The run's name in the trajectory legend.
    #[arg(long, default_value = "balanced + balance-plant")]
    label: String,
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("balance-report: {message}");
            ExitCode::from(2)
        }
    }
}

fn run(args: &Args) -> Result<(), String> {
    std::fs::create_dir_all(&args.out_dir)
        .map_err(|e| format!("{}: cannot create: {e}", args.out_dir.display()))?;
    let trajectory_png = args.out_dir.join("trajectory.png");
    plot_trajectory(
        &args.trajectory,
        &trajectory_png,
        &format!("closed loop over iceoryx2: {}", args.trajectory.display()),
        &args.label,
    )
    .map_err(|e| e.to_string())?;

    let histograms = read_interval_log(&args.hlog).map_err(|e| e.to_string())?;
    // The daemon's stages in its report order, then any other tag the log carries.
    let mut series = Vec::new();
    for stage in Stage::ALL {
        if let Some(h) = histograms.get(stage.tag()) {
            series.push(Series {
                label: stage.label().to_string(),
                histogram: h,
                dashed: false,
            });
        }
    }
    for (tag, h) in &histograms {
        if !Stage::ALL.iter().any(|s| s.tag() == tag) {
            series.push(Series {
                label: if tag.is_empty() {
                    "untagged".into()
                } else {
                    tag.clone()
                },
                histogram: h,
                dashed: false,
            });
        }
    }
    let latency_png = args.out_dir.join("latency.png");
    plot_percentiles(
        &latency_png,
        &format!("latency per stage: {}", args.hlog.display()),
        &series,
    )
    .map_err(|e| e.to_string())?;
    println!(
        "figures: {} {}",
        trajectory_png.display(),
        latency_png.display()
    );
    Ok(())
}
