//! The latency suite (`balance-bench latency`): floors, the product once per wait strategy,
//! the cost of recording, the Rust and the Python driver, the hardware chain (IMU sample →
//! torque frame through balance-odrive), the fleet bridge (balance-zenoh on against off), ratios, scaling and goals, all measured in one run on one machine, written to
//! `DIR/report.md`, `DIR/latency.png` and one interval log per row.
//!
//! Layout on the CPUs (`--cpus A,B`): A is the control side (the daemon's control thread, the
//! pong, the timer floor, cyclictest), B the plant side (balance-plant, the ping). The
//! control side runs SCHED_FIFO at `--priority`, memory locked. The plant side stands in for
//! a motor driver, which runs real-time too: SCHED_FIFO at `--plant-priority` (default ten
//! below the control side; 0 for SCHED_OTHER). Without it a plant descheduled for three
//! periods by any other process on the machine makes the daemon stop for stale samples and
//! the robot fall, which would measure the neighbours, not the product.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use hdrhistogram::Histogram;

use crate::chain::run_chain;
use crate::compute::{in_process_loop, rbf_scaling};
use crate::fleet::run_fleet;
use crate::hist::write_interval_log;
use crate::machine::Machine;
use crate::pingpong::{ping_pong, PingPongResult, Transport, REPLY_TIMEOUT};
use crate::plot::{plot_percentiles, Series};
use crate::procs::{sweep_stale, Guard, Namespace};
use crate::product::{
    check_config, config_file, daemon_sets, locate_python, parse_lockstep, run_pairs,
    run_pairs_driven_by, target_dir, Binaries, DaemonSpec, DriverProgram, PairRun, PairSpec,
    PlantMode, Recording,
};
use crate::report::Report;
use crate::results::{
    budget_for, policy_text, DriverRow, DriverRun, FloorRow, LockstepRow, Options, ProductRow,
    RateRow, RecordingCost, RecordingRow, Results, RobotsRow, BUDGET_US,
};
use crate::timer::{cyclictest_path, run_cyclictest, timer_floor};

/// CPU hogs for `--load`: stress-ng when installed, else this binary's hidden `hog`, on every
/// CPU except the control side's (all CPUs when that leaves none), SCHED_OTHER.
struct Load {
    _hogs: Vec<Guard>,
    description: String,
}

fn start_load(exe: &Path, options: &Options, seconds: u64) -> Result<Load, String> {
    let cpus: Vec<usize> = (0..std::thread::available_parallelism().map_or(1, |n| n.get()))
        .filter(|c| Some(*c) != options.control_cpu)
        .collect();
    let cpus = if cpus.is_empty() {
        options.control_cpu.into_iter().collect()
    } else {
        cpus
    };
    let stress = std::env::var_os("PATH").and_then(|p| {
        std::env::split_paths(&p)
            .map(|d| d.join("stress-ng"))
            .find(|p| p.is_file())
    });
    let mut hogs = Vec::new();
    let description = if let Some(stress) = stress {
        let mut cmd = Command::new(&stress);
        cmd.args(["--cpu", &cpus.len().to_string()])
            .args(["--timeout", &format!("{seconds}s"), "--quiet"])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null());
        hogs.push(Guard::spawn(&mut cmd, "stress-ng", Some(&cpus)).map_err(|e| e.to_string())?);
        format!("stress-ng --cpu {} on CPUs {cpus:?}", cpus.len())
    } else {
        for &cpu in &cpus {
            let mut cmd = Command::new(exe);
            cmd.args(["hog", "--seconds", &seconds.to_string()]);
            hogs.push(Guard::spawn(&mut cmd, "hog", Some(&[cpu])).map_err(|e| e.to_string())?);
        }
        format!("balance-bench hog (busy loop; stress-ng not installed) on CPUs {cpus:?}")
    };
    Ok(Load {
        _hogs: hogs,
        description,
    })
}

/// Progress on stderr: one line per row, so a CI log shows where the time went.
struct Progress {
    started: Instant,
}

impl Progress {
    fn row(&self, name: &str) {
        eprintln!(
            "balance-bench: [{:6.1} s] {name}",
            self.started.elapsed().as_secs_f64()
        );
    }
}

/// Runs the suite and writes its files; returns the path of the report.
pub fn run(options: Options) -> Result<PathBuf, String> {
    let started = Instant::now();
    sweep_stale();
    std::fs::create_dir_all(&options.out)
        .map_err(|e| format!("{}: cannot create: {e}", options.out.display()))?;
    let out = std::path::absolute(&options.out).map_err(|e| e.to_string())?;
    let bins = Binaries::beside_this_exe(options.build)?;
    let logs_dir = out.join("logs");
    std::fs::create_dir_all(&logs_dir).map_err(|e| e.to_string())?;
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let machine = Machine::probe();
    let progress = Progress { started };
    let period_ns = 1_000_000_000 / u64::from(options.rate_hz);
    let d = options.duration;
    let scaling_d = if options.quick {
        Duration::from_millis(1500)
    } else {
        d.min(Duration::from_secs(10))
    };

    let load = if options.load {
        // Generous: the suite stops the hogs when it ends; the bound only covers a suite
        // killed so hard that even the death signal is lost.
        let bound = 60 + 30 * d.as_secs() + 60 * scaling_d.as_secs();
        Some(start_load(&exe, &options, bound)?)
    } else {
        None
    };

    // Floors.
    let mut floors = Vec::new();
    for hold in [false, true] {
        let (key, name) = if hold {
            ("timer-dma", "timer floor, /dev/cpu_dma_latency = 0")
        } else {
            ("timer", "timer floor")
        };
        progress.row(name);
        let lateness = timer_floor(options.control_cpu, options.priority, period_ns, d, hold)
            .map_err(|e| format!("{name}: {e}"))?;
        floors.push(FloorRow {
            key: key.into(),
            name: name.into(),
            what: format!(
                "clock_nanosleep TIMER_ABSTIME every {} µs, SCHED_FIFO {} on CPU {}: wake-up \
                 lateness",
                period_ns / 1000,
                options.priority,
                cpu_text(options.control_cpu)
            ),
            histograms: vec![("lateness", lateness)],
            notes: String::new(),
        });
    }
    let cyclictest = match cyclictest_path() {
        None => Err("not installed (rt-tests)".to_string()),
        Some(path) => {
            progress.row("cyclictest");
            let ns = Namespace::new("cyclictest").map_err(|e| e.to_string())?;
            match run_cyclictest(
                &path,
                options.control_cpu,
                options.priority,
                period_ns,
                d,
                &ns.dir,
            ) {
                Ok(c) => {
                    floors.push(FloorRow {
                        key: "cyclictest".into(),
                        name: "cyclictest".into(),
                        what: "cyclictest, same period, priority and CPU (holds \
                               /dev/cpu_dma_latency = 0 itself); 1 µs buckets"
                            .into(),
                        histograms: vec![("latency", c.histogram)],
                        notes: if c.overflows > 0 {
                            format!("{} samples above 20 ms, charted at 20 ms", c.overflows)
                        } else {
                            String::new()
                        },
                    });
                    Ok((c.command, c.summary))
                }
                Err(e) => Err(format!("failed: {e}")),
            }
        }
    };
    for transport in Transport::ALL {
        progress.row(&format!("transport floor: {}", transport.label()));
        let ns = Namespace::new(transport.name()).map_err(|e| e.to_string())?;
        let PingPongResult {
            one_way,
            round_trip,
            sent,
            lost,
            skipped_ticks,
        } = ping_pong(&exe, transport, &ns, &options.placement(), period_ns, d)
            .map_err(|e| format!("ping-pong {}: {e}", transport.name()))?;
        let mut notes = format!("{sent} sent, {lost} without a reply within {REPLY_TIMEOUT:?}");
        if skipped_ticks > 0 {
            notes += &format!(", {skipped_ticks} pacing ticks skipped behind late replies");
        }
        floors.push(FloorRow {
            key: format!("transport-{}", transport.name()),
            name: format!("transport: {}", transport.label()),
            what: format!(
                "ping ({}, CPU {}) every {} µs ↔ pong process (SCHED_FIFO {}, CPU {}); \
                 StateSample out, CurrentCommand back",
                policy_text(options.plant_priority),
                cpu_text(options.plant_cpu),
                period_ns / 1000,
                options.priority,
                cpu_text(options.control_cpu)
            ),
            histograms: vec![("one_way", one_way), ("round_trip", round_trip)],
            notes,
        });
    }
    for floor in &floors {
        let hists: Vec<(&str, &Histogram<u64>)> =
            floor.histograms.iter().map(|(t, h)| (*t, h)).collect();
        write_interval_log(
            &out.join(format!("{}.hlog", floor.key)),
            &floor.name,
            d,
            &hists,
        )
        .map_err(|e| e.to_string())?;
    }

    // The product, once per wait strategy.
    let spec = |trigger: &'static str, wait: &'static str| DaemonSpec {
        rate_hz: options.rate_hz,
        trigger,
        wait,
        cpu: options.control_cpu,
        priority: options.priority,
        budget_us: budget_for(options.rate_hz),
        record: Recording::Off,
    };
    let strategies = [
        (
            "event",
            "on-state trigger, event wait",
            spec("on-state", "event"),
        ),
        (
            "spin",
            "on-state trigger, spin wait",
            spec("on-state", "spin"),
        ),
        ("periodic", "periodic trigger", spec("periodic", "event")),
        (
            "hybrid",
            "on-state trigger, hybrid wait",
            spec("on-state", "hybrid"),
        ),
    ];
    let mut products = Vec::new();
    for (key, name, spec) in strategies {
        progress.row(&format!("product: {name}"));
        let ns = Namespace::new(key).map_err(|e| e.to_string())?;
        let probe = daemon_sets(&ns, &spec, PlantMode::Realtime);
        let outcome = match check_config(&bins, &probe) {
            Err(e) => Err(format!("skipped: this balanced rejects its config: {e}")),
            Ok(()) => one_pair(
                &bins,
                &ns,
                &spec,
                &out.join(format!("product-{key}.hlog")),
                &logs_dir.join(format!("product-{key}")),
                &options,
                d,
            ),
        };
        if let Err(e) = &outcome {
            eprintln!("balance-bench: {name}: {e}");
        }
        products.push(ProductRow {
            key: key.into(),
            name: name.into(),
            spec,
            outcome,
        });
    }

    // The cost of recording: the event row again, without a record, with CSV and with MCAP,
    // back to back so that the three see the same host.
    let mut recordings = Vec::new();
    for recording in Recording::ALL {
        progress.row(&format!("recording: event wait, {}", recording.label()));
        let key = recording.key();
        let ns = Namespace::new(&format!("record-{key}")).map_err(|e| e.to_string())?;
        let outcome = one_pair(
            &bins,
            &ns,
            &DaemonSpec {
                record: recording,
                ..spec("on-state", "event")
            },
            &out.join(format!("record-{key}.hlog")),
            &logs_dir.join(format!("record-{key}")),
            &options,
            d,
        )
        .map(|run| RecordingCost::of(&run));
        if let Err(e) = &outcome {
            eprintln!("balance-bench: recording {}: {e}", recording.label());
        }
        recordings.push(RecordingRow { recording, outcome });
    }

    // Drivers: the event row's daemon at 1 kHz (the rate the Python example runs at) served
    // by the Rust Driver and by the Python example, back to back on the same host.
    let python = target_dir()
        .and_then(|target| locate_python(std::env::var_os("BALANCE_PYTHON"), &target))
        .map(|python| DriverProgram::PythonExample { python });
    let driver_spec = DaemonSpec {
        rate_hz: 1000,
        budget_us: budget_for(1000),
        ..spec("on-state", "event")
    };
    let mut drivers = Vec::new();
    for (key, name, answer_wait, program) in [
        (
            "driver-rust",
            "Rust Driver (balance-plant --mode realtime)",
            "half a period, 500 µs",
            Ok(DriverProgram::Plant),
        ),
        (
            "driver-python",
            "Python (client-lib/python/examples/motor_driver.py)",
            "its CONFIG's answer_wait_ms, 400 µs",
            python,
        ),
    ] {
        progress.row(&format!("drivers: {name}"));
        let outcome = match program {
            Err(why) => Err(format!("not run: {why}")),
            Ok(program) => Namespace::new(key)
                .map_err(|e| e.to_string())
                .and_then(|ns| {
                    one_pair_driven_by(
                        &bins,
                        &ns,
                        &driver_spec,
                        &out.join(format!("{key}.hlog")),
                        &logs_dir.join(key),
                        &options,
                        d,
                        &program,
                    )
                })
                .and_then(|run| DriverRun::of(&run)),
        };
        if let Err(e) = &outcome {
            eprintln!("balance-bench: {name}: {e}");
        }
        drivers.push(DriverRow {
            key,
            name,
            answer_wait,
            outcome,
        });
    }

    // The hardware chain: the drivers' daemon served by balance-odrive on emulated hardware.
    progress.row("hardware chain: balance-odrive on emulated ODrive axes and IIO IMU");
    let chain = Namespace::new("chain")
        .map_err(|e| e.to_string())
        .and_then(|ns| {
            run_chain(
                &bins,
                &ns,
                &driver_spec,
                &out.join("chain.hlog"),
                &logs_dir.join("chain"),
                options.plant_cpu,
                options.plant_priority,
                d,
            )
        });
    if let Err(e) = &chain {
        eprintln!("balance-bench: hardware chain: {e}");
    }

    // The fleet bridge: the event row's pair without and with balance-zenoh.
    progress.row("fleet: the event row without and with balance-zenoh publishing every cycle");
    let event_spec = spec("on-state", "event");
    let fleet = run_fleet(
        &bins,
        &logs_dir.join("fleet"),
        options.plant_cpu,
        &mut |ns, key| {
            one_pair_driven_by(
                &bins,
                ns,
                &event_spec,
                &out.join(format!("{key}.hlog")),
                &logs_dir.join(key),
                &options,
                d,
                &DriverProgram::Plant,
            )
        },
    );
    if let Err(e) = &fleet {
        eprintln!("balance-bench: fleet: {e}");
    }

    // Scaling.
    let scaling_dir = out.join("scaling");
    std::fs::create_dir_all(&scaling_dir).map_err(|e| e.to_string())?;
    let rate_list: &[u32] = if options.quick {
        &[100, 1000, 10_000]
    } else {
        &[100, 200, 500, 1000, 2000, 5000, 10_000]
    };
    let mut rates = Vec::new();
    for &rate_hz in rate_list {
        progress.row(&format!("scaling: {rate_hz} Hz, event"));
        let ns = Namespace::new(&format!("rate{rate_hz}")).map_err(|e| e.to_string())?;
        let spec = DaemonSpec {
            rate_hz,
            ..spec("on-state", "event")
        };
        let spec = DaemonSpec {
            budget_us: budget_for(rate_hz),
            ..spec
        };
        let outcome = one_pair(
            &bins,
            &ns,
            &spec,
            &scaling_dir.join(format!("rate-{rate_hz}hz.hlog")),
            &logs_dir.join(format!("rate-{rate_hz}hz")),
            &options,
            scaling_d,
        );
        rates.push(RateRow {
            rate_hz,
            budget_us: spec.budget_us,
            outcome,
        });
    }
    progress.row("scaling: AHSMC step against RBF width");
    let rbf = if options.quick {
        rbf_scaling(3, 10.0)
    } else {
        rbf_scaling(15, 40.0)
    };
    let mut robots = Vec::new();
    for n in [1usize, 2, 4, 8] {
        progress.row(&format!("scaling: {n} daemon + plant pairs"));
        let namespaces: Result<Vec<Namespace>, String> = (0..n)
            .map(|i| Namespace::new(&format!("robots{n}x{i}")).map_err(|e| e.to_string()))
            .collect();
        let namespaces = namespaces?;
        let pairs: Vec<PairSpec<'_>> = namespaces
            .iter()
            .enumerate()
            .map(|(i, ns)| PairSpec {
                ns,
                daemon: spec("on-state", "event"),
                hlog: scaling_dir.join(format!("robots-{n}-{i}.hlog")),
                plant_cpu: options.plant_cpu,
                plant_priority: options.plant_priority,
                logs: Some(logs_dir.join(format!("robots-{n}-{i}"))),
            })
            .collect();
        robots.push(RobotsRow {
            n,
            outcome: run_pairs(&bins, &pairs, PlantMode::Realtime, scaling_d),
        });
    }
    // 20 s of simulated time even with --quick: at the 100 000 cycles/s of the goal that is
    // 0.2 s of wall time, and 5 000 cycles timed to the millisecond could not resolve it.
    let lockstep_sim = Duration::from_secs(20);
    let mut lockstep = Vec::new();
    for (wait, name) in [
        ("event", "lockstep over IPC, daemon wait = event"),
        ("spin", "lockstep over IPC, daemon wait = spin"),
    ] {
        progress.row(&format!("scaling: {name}"));
        let ns = Namespace::new(&format!("lockstep-{wait}")).map_err(|e| e.to_string())?;
        let pair = PairSpec {
            ns: &ns,
            daemon: DaemonSpec {
                rate_hz: 1000,
                budget_us: BUDGET_US,
                ..spec("on-state", wait)
            },
            hlog: scaling_dir.join(format!("lockstep-{wait}.hlog")),
            plant_cpu: options.plant_cpu,
            plant_priority: options.plant_priority,
            logs: Some(logs_dir.join(format!("lockstep-{wait}"))),
        };
        let outcome = run_pairs(
            &bins,
            std::slice::from_ref(&pair),
            PlantMode::Lockstep,
            lockstep_sim,
        )
        .and_then(|runs| {
            let line = runs
                .first()
                .map(|r| r.plant_line.clone())
                .unwrap_or_default();
            parse_lockstep(&line).ok_or(format!("no lockstep line in the plant's output: {line:?}"))
        });
        lockstep.push(LockstepRow {
            name: name.into(),
            outcome,
        });
    }
    progress.row("scaling: in-process simulator");
    lockstep.push(LockstepRow {
        name: "in-process (balance_plant::closed_loop::run, AHSMC, paper-nominal 20 s)".into(),
        outcome: in_process_loop(&config_file("scenarios/paper-nominal.toml")),
    });
    let load_description = load.as_ref().map(|l| l.description.clone());
    drop(load);

    let results = Results {
        options,
        machine,
        floors,
        cyclictest,
        products,
        recordings,
        drivers,
        chain,
        fleet,
        rates,
        rbf,
        robots,
        lockstep,
        load: load_description,
        wall: started.elapsed(),
        load_after: crate::machine::load_average(),
    };
    let chart = out.join("latency.png");
    draw_chart(&results, &chart)?;
    let report = Report::new(&results).render();
    let path = out.join("report.md");
    std::fs::write(&path, report).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(path)
}

fn cpu_text(cpu: Option<usize>) -> String {
    cpu.map(|c| c.to_string()).unwrap_or_else(|| "any".into())
}

fn one_pair(
    bins: &Binaries,
    ns: &Namespace,
    spec: &DaemonSpec,
    hlog: &Path,
    logs: &Path,
    options: &Options,
    duration: Duration,
) -> Result<PairRun, String> {
    one_pair_driven_by(
        bins,
        ns,
        spec,
        hlog,
        logs,
        options,
        duration,
        &DriverProgram::Plant,
    )
}

#[allow(clippy::too_many_arguments)]
fn one_pair_driven_by(
    bins: &Binaries,
    ns: &Namespace,
    spec: &DaemonSpec,
    hlog: &Path,
    logs: &Path,
    options: &Options,
    duration: Duration,
    driver: &DriverProgram,
) -> Result<PairRun, String> {
    let pair = PairSpec {
        ns,
        daemon: spec.clone(),
        hlog: hlog.to_path_buf(),
        plant_cpu: options.plant_cpu,
        plant_priority: options.plant_priority,
        logs: Some(logs.to_path_buf()),
    };
    let mut runs = run_pairs_driven_by(
        bins,
        std::slice::from_ref(&pair),
        PlantMode::Realtime,
        duration,
        driver,
    )?;
    runs.pop().ok_or_else(|| "no run".to_string())
}

/// All rows on one chart: each floor's main histogram (dashed) and each product row's
/// end-to-end latency (solid).
fn draw_chart(results: &Results, path: &Path) -> Result<(), String> {
    let mut series = Vec::new();
    for floor in &results.floors {
        if let Some((tag, h)) = floor.histograms.first() {
            let what = match *tag {
                "one_way" => "one way",
                "lateness" => "wake-up lateness",
                _ => "latency",
            };
            series.push(Series {
                label: format!("{} ({what})", floor.name),
                histogram: h,
                dashed: true,
            });
        }
    }
    for row in &results.products {
        if let Ok(run) = &row.outcome {
            if let Some(h) = run.stage("end_to_end") {
                series.push(Series {
                    label: format!("balanced, {} (end-to-end)", row.name),
                    histogram: h,
                    dashed: false,
                });
            }
        }
    }
    let o = &results.options;
    plot_percentiles(
        path,
        &format!(
            "latency suite at {} Hz, {} s per row{}: floors dashed, product solid",
            o.rate_hz,
            o.duration.as_secs_f64(),
            if o.load { ", under load" } else { "" }
        ),
        &series,
    )
    .map_err(|e| e.to_string())
}

/// The hidden `hog` subcommand: a busy loop for `seconds` (the `--load` fallback).
pub fn hog(seconds: f64) {
    let end = Instant::now() + Duration::from_secs_f64(seconds.max(0.0));
    let mut x = 0u64;
    while Instant::now() < end {
        for _ in 0..10_000 {
            x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
        }
    }
}

/// Output file names relative to the report.
pub fn hlog_name(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_default()
}
