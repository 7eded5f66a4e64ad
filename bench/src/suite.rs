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

use crate::chain::{run_chain, ChainRun};
use crate::compute::{in_process_loop, rbf_scaling, RbfTiming};
use crate::fleet::{run_fleet, FleetRun};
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
    let suite = Suite::prepare(&options, started)?;
    let machine = Machine::probe();
    let load = suite.start_load_if_asked()?;
    let (floors, cyclictest) = suite.floors()?;
    let products = suite.products()?;
    let recordings = suite.recordings()?;
    let drivers = suite.drivers();
    let chain = suite.chain();
    let fleet = suite.fleet();
    let Scaling {
        rates,
        rbf,
        robots,
        lockstep,
    } = suite.scaling()?;
    let load_description = load.as_ref().map(|l| l.description.clone());
    drop(load);
    let out = suite.out;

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
    write_report(&results, &out)
}

/// Draws the chart and writes the report beside it; returns the report's path.
fn write_report(results: &Results, out: &Path) -> Result<PathBuf, String> {
    let chart = out.join("latency.png");
    draw_chart(results, &chart)?;
    let report = Report::new(results).render();
    let path = out.join("report.md");
    std::fs::write(&path, report).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(path)
}

/// What every row of one run shares: the binaries, where the files go, the placement and how
/// long a row runs.
struct Suite<'a> {
    options: &'a Options,
    bins: Binaries,
    exe: PathBuf,
    /// The absolute output directory.
    out: PathBuf,
    /// Each pair's daemon and plant output and trajectory, beside the report.
    logs_dir: PathBuf,
    progress: Progress,
    period_ns: u64,
    /// How long a floor, product, recording, driver, chain or fleet row runs.
    row_duration: Duration,
    /// How long a rate or robots row runs: shorter, as the scaling section has many.
    scaling_duration: Duration,
}

/// cyclictest's command and summary, or why it did not run.
type CyclictestOutcome = Result<(String, String), String>;

/// The rows of the scaling section.
struct Scaling {
    rates: Vec<RateRow>,
    rbf: Result<Vec<RbfTiming>, String>,
    robots: Vec<RobotsRow>,
    lockstep: Vec<LockstepRow>,
}

impl<'a> Suite<'a> {
    fn prepare(options: &'a Options, started: Instant) -> Result<Self, String> {
        std::fs::create_dir_all(&options.out)
            .map_err(|e| format!("{}: cannot create: {e}", options.out.display()))?;
        let out = std::path::absolute(&options.out).map_err(|e| e.to_string())?;
        let bins = Binaries::beside_this_exe(options.build)?;
        let logs_dir = out.join("logs");
        std::fs::create_dir_all(&logs_dir).map_err(|e| e.to_string())?;
        let exe = std::env::current_exe().map_err(|e| e.to_string())?;
        let row_duration = options.duration;
        Ok(Suite {
            options,
            bins,
            exe,
            out,
            logs_dir,
            progress: Progress { started },
            period_ns: 1_000_000_000 / u64::from(options.rate_hz),
            row_duration,
            scaling_duration: if options.quick {
                Duration::from_millis(1500)
            } else {
                row_duration.min(Duration::from_secs(10))
            },
        })
    }

    fn start_load_if_asked(&self) -> Result<Option<Load>, String> {
        if !self.options.load {
            return Ok(None);
        }
        // Generous: the suite stops the hogs when it ends; the bound only covers a suite
        // killed so hard that even the death signal is lost.
        let bound = 60 + 30 * self.row_duration.as_secs() + 60 * self.scaling_duration.as_secs();
        start_load(&self.exe, self.options, bound).map(Some)
    }

    /// The timer floors, cyclictest and the transport floors, each written to its interval
    /// log; with cyclictest's command and summary, or why it did not run.
    fn floors(&self) -> Result<(Vec<FloorRow>, CyclictestOutcome), String> {
        let mut floors = self.timer_floors()?;
        let cyclictest = match cyclictest_path() {
            None => Err("not installed (rt-tests)".to_string()),
            Some(path) => self.cyclictest(&path, &mut floors)?,
        };
        floors.extend(self.transport_floors()?);
        for floor in &floors {
            let hists: Vec<(&str, &Histogram<u64>)> =
                floor.histograms.iter().map(|(t, h)| (*t, h)).collect();
            write_interval_log(
                &self.out.join(format!("{}.hlog", floor.key)),
                &floor.name,
                self.row_duration,
                &hists,
            )
            .map_err(|e| e.to_string())?;
        }
        Ok((floors, cyclictest))
    }

    fn timer_floors(&self) -> Result<Vec<FloorRow>, String> {
        let o = self.options;
        let mut floors = Vec::new();
        for hold in [false, true] {
            let (key, name) = if hold {
                ("timer-dma", "timer floor, /dev/cpu_dma_latency = 0")
            } else {
                ("timer", "timer floor")
            };
            self.progress.row(name);
            let lateness = timer_floor(
                o.control_cpu,
                o.priority,
                self.period_ns,
                self.row_duration,
                hold,
            )
            .map_err(|e| format!("{name}: {e}"))?;
            floors.push(FloorRow {
                key: key.into(),
                name: name.into(),
                what: format!(
                    "clock_nanosleep TIMER_ABSTIME every {} µs, SCHED_FIFO {} on CPU {}: wake-up \
                     lateness",
                    self.period_ns / 1000,
                    o.priority,
                    cpu_text(o.control_cpu)
                ),
                histograms: vec![("lateness", lateness)],
                notes: String::new(),
            });
        }
        Ok(floors)
    }

    /// Runs cyclictest and adds its floor to `floors`; the error is a namespace that could
    /// not be made, a failed run is the outcome.
    fn cyclictest(
        &self,
        path: &Path,
        floors: &mut Vec<FloorRow>,
    ) -> Result<CyclictestOutcome, String> {
        let o = self.options;
        self.progress.row("cyclictest");
        let ns = Namespace::new("cyclictest").map_err(|e| e.to_string())?;
        let run = run_cyclictest(
            path,
            o.control_cpu,
            o.priority,
            self.period_ns,
            self.row_duration,
            &ns.dir,
        );
        Ok(match run {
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
        })
    }

    fn transport_floors(&self) -> Result<Vec<FloorRow>, String> {
        let o = self.options;
        let mut floors = Vec::new();
        for transport in Transport::ALL {
            self.progress
                .row(&format!("transport floor: {}", transport.label()));
            let ns = Namespace::new(transport.name()).map_err(|e| e.to_string())?;
            let PingPongResult {
                one_way,
                round_trip,
                sent,
                lost,
                skipped_ticks,
            } = ping_pong(
                &self.exe,
                transport,
                &ns,
                &o.placement(),
                self.period_ns,
                self.row_duration,
            )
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
                    policy_text(o.plant_priority),
                    cpu_text(o.plant_cpu),
                    self.period_ns / 1000,
                    o.priority,
                    cpu_text(o.control_cpu)
                ),
                histograms: vec![("one_way", one_way), ("round_trip", round_trip)],
                notes,
            });
        }
        Ok(floors)
    }

    /// The daemon of the suite's rate, placement and budget, without a record.
    fn spec(&self, trigger: &'static str, wait: &'static str) -> DaemonSpec {
        DaemonSpec {
            rate_hz: self.options.rate_hz,
            trigger,
            wait,
            cpu: self.options.control_cpu,
            priority: self.options.priority,
            budget_us: budget_for(self.options.rate_hz),
            record: Recording::Off,
        }
    }

    /// The event row's daemon at another rate, with that rate's budget.
    fn event_spec_at(&self, rate_hz: u32) -> DaemonSpec {
        DaemonSpec {
            rate_hz,
            budget_us: budget_for(rate_hz),
            ..self.spec("on-state", "event")
        }
    }

    /// A pair in `ns` that writes `DIR/NAME.hlog` and keeps its logs as `logs/NAME`.
    fn pair_spec<'n>(
        &self,
        ns: &'n Namespace,
        daemon: DaemonSpec,
        hlog_dir: &Path,
        name: &str,
    ) -> PairSpec<'n> {
        PairSpec {
            ns,
            daemon,
            hlog: hlog_dir.join(format!("{name}.hlog")),
            plant_cpu: self.options.plant_cpu,
            plant_priority: self.options.plant_priority,
            logs: Some(self.logs_dir.join(name)),
        }
    }

    /// One real-time pair, its plant side played by `driver`.
    fn run_pair(
        &self,
        ns: &Namespace,
        daemon: &DaemonSpec,
        hlog_dir: &Path,
        name: &str,
        duration: Duration,
        driver: &DriverProgram,
    ) -> Result<PairRun, String> {
        let pair = self.pair_spec(ns, daemon.clone(), hlog_dir, name);
        let mut runs = run_pairs_driven_by(
            &self.bins,
            std::slice::from_ref(&pair),
            PlantMode::Realtime,
            duration,
            driver,
        )?;
        runs.pop().ok_or_else(|| "no run".to_string())
    }

    /// The product, once per wait strategy.
    fn products(&self) -> Result<Vec<ProductRow>, String> {
        let strategies = [
            (
                "event",
                "on-state trigger, event wait",
                ("on-state", "event"),
            ),
            ("spin", "on-state trigger, spin wait", ("on-state", "spin")),
            ("periodic", "periodic trigger", ("periodic", "event")),
            (
                "hybrid",
                "on-state trigger, hybrid wait",
                ("on-state", "hybrid"),
            ),
        ];
        let mut products = Vec::new();
        for (key, name, (trigger, wait)) in strategies {
            let spec = self.spec(trigger, wait);
            self.progress.row(&format!("product: {name}"));
            let ns = Namespace::new(key).map_err(|e| e.to_string())?;
            let probe = daemon_sets(&ns, &spec, PlantMode::Realtime);
            let outcome = match check_config(&self.bins, &probe) {
                Err(e) => Err(format!("skipped: this balanced rejects its config: {e}")),
                Ok(()) => self.run_pair(
                    &ns,
                    &spec,
                    &self.out,
                    &format!("product-{key}"),
                    self.row_duration,
                    &DriverProgram::Plant,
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
        Ok(products)
    }

    /// The cost of recording: the event row again, without a record, with CSV and with MCAP,
    /// back to back so that the three see the same host.
    fn recordings(&self) -> Result<Vec<RecordingRow>, String> {
        let mut recordings = Vec::new();
        for recording in Recording::ALL {
            self.progress
                .row(&format!("recording: event wait, {}", recording.label()));
            let key = recording.key();
            let ns = Namespace::new(&format!("record-{key}")).map_err(|e| e.to_string())?;
            let spec = DaemonSpec {
                record: recording,
                ..self.spec("on-state", "event")
            };
            let outcome = self
                .run_pair(
                    &ns,
                    &spec,
                    &self.out,
                    &format!("record-{key}"),
                    self.row_duration,
                    &DriverProgram::Plant,
                )
                .map(|run| RecordingCost::of(&run));
            if let Err(e) = &outcome {
                eprintln!("balance-bench: recording {}: {e}", recording.label());
            }
            recordings.push(RecordingRow { recording, outcome });
        }
        Ok(recordings)
    }

    /// Drivers: the event row's daemon at 1 kHz (the rate the Python example runs at) served
    /// by the Rust Driver and by the Python example, back to back on the same host.
    fn drivers(&self) -> Vec<DriverRow> {
        let python = target_dir()
            .and_then(|target| locate_python(std::env::var_os("BALANCE_PYTHON"), &target))
            .map(|python| DriverProgram::PythonExample { python });
        let driver_spec = self.event_spec_at(1000);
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
            self.progress.row(&format!("drivers: {name}"));
            let outcome = match program {
                Err(why) => Err(format!("not run: {why}")),
                Ok(program) => Namespace::new(key)
                    .map_err(|e| e.to_string())
                    .and_then(|ns| {
                        self.run_pair(
                            &ns,
                            &driver_spec,
                            &self.out,
                            key,
                            self.row_duration,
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
        drivers
    }

    /// The hardware chain: the drivers' daemon served by balance-odrive on emulated hardware.
    fn chain(&self) -> Result<ChainRun, String> {
        self.progress
            .row("hardware chain: balance-odrive on emulated ODrive axes and IIO IMU");
        let chain = Namespace::new("chain")
            .map_err(|e| e.to_string())
            .and_then(|ns| {
                run_chain(
                    &self.bins,
                    &ns,
                    &self.event_spec_at(1000),
                    &self.out.join("chain.hlog"),
                    &self.logs_dir.join("chain"),
                    self.options.plant_cpu,
                    self.options.plant_priority,
                    self.row_duration,
                )
            });
        if let Err(e) = &chain {
            eprintln!("balance-bench: hardware chain: {e}");
        }
        chain
    }

    /// The fleet bridge: the event row's pair without and with balance-zenoh.
    fn fleet(&self) -> Result<FleetRun, String> {
        self.progress
            .row("fleet: the event row without and with balance-zenoh publishing every cycle");
        let event_spec = self.spec("on-state", "event");
        let fleet = run_fleet(
            &self.bins,
            &self.logs_dir.join("fleet"),
            self.options.plant_cpu,
            &mut |ns, key| {
                self.run_pair(
                    ns,
                    &event_spec,
                    &self.out,
                    key,
                    self.row_duration,
                    &DriverProgram::Plant,
                )
            },
        );
        if let Err(e) = &fleet {
            eprintln!("balance-bench: fleet: {e}");
        }
        fleet
    }

    /// Scaling: the event row against the rate, the AHSMC step against the RBF width, the
    /// event row against the number of pairs, and closed loops as fast as they go.
    fn scaling(&self) -> Result<Scaling, String> {
        let scaling_dir = self.out.join("scaling");
        std::fs::create_dir_all(&scaling_dir).map_err(|e| e.to_string())?;
        let rates = self.rates(&scaling_dir)?;
        self.progress.row("scaling: AHSMC step against RBF width");
        let rbf = if self.options.quick {
            rbf_scaling(3, 10.0)
        } else {
            rbf_scaling(15, 40.0)
        };
        let robots = self.robots(&scaling_dir)?;
        let lockstep = self.lockstep(&scaling_dir)?;
        Ok(Scaling {
            rates,
            rbf,
            robots,
            lockstep,
        })
    }

    fn rates(&self, scaling_dir: &Path) -> Result<Vec<RateRow>, String> {
        let rate_list: &[u32] = if self.options.quick {
            &[100, 1000, 10_000]
        } else {
            &[100, 200, 500, 1000, 2000, 5000, 10_000]
        };
        let mut rates = Vec::new();
        for &rate_hz in rate_list {
            self.progress.row(&format!("scaling: {rate_hz} Hz, event"));
            let ns = Namespace::new(&format!("rate{rate_hz}")).map_err(|e| e.to_string())?;
            let spec = self.event_spec_at(rate_hz);
            let outcome = self.run_pair(
                &ns,
                &spec,
                scaling_dir,
                &format!("rate-{rate_hz}hz"),
                self.scaling_duration,
                &DriverProgram::Plant,
            );
            rates.push(RateRow {
                rate_hz,
                budget_us: spec.budget_us,
                outcome,
            });
        }
        Ok(rates)
    }

    fn robots(&self, scaling_dir: &Path) -> Result<Vec<RobotsRow>, String> {
        let mut robots = Vec::new();
        for n in [1usize, 2, 4, 8] {
            self.progress
                .row(&format!("scaling: {n} daemon + plant pairs"));
            let namespaces: Result<Vec<Namespace>, String> = (0..n)
                .map(|i| Namespace::new(&format!("robots{n}x{i}")).map_err(|e| e.to_string()))
                .collect();
            let namespaces = namespaces?;
            let pairs: Vec<PairSpec<'_>> = namespaces
                .iter()
                .enumerate()
                .map(|(i, ns)| {
                    let daemon = self.spec("on-state", "event");
                    self.pair_spec(ns, daemon, scaling_dir, &format!("robots-{n}-{i}"))
                })
                .collect();
            robots.push(RobotsRow {
                n,
                outcome: run_pairs(
                    &self.bins,
                    &pairs,
                    PlantMode::Realtime,
                    self.scaling_duration,
                ),
            });
        }
        Ok(robots)
    }

    /// Closed loops as fast as they go: lockstep over IPC per daemon wait, and in-process.
    fn lockstep(&self, scaling_dir: &Path) -> Result<Vec<LockstepRow>, String> {
        // 20 s of simulated time even with --quick: at the 100 000 cycles/s of the goal that is
        // 0.2 s of wall time, and 5 000 cycles timed to the millisecond could not resolve it.
        let lockstep_sim = Duration::from_secs(20);
        let mut lockstep = Vec::new();
        for (wait, name) in [
            ("event", "lockstep over IPC, daemon wait = event"),
            ("spin", "lockstep over IPC, daemon wait = spin"),
        ] {
            self.progress.row(&format!("scaling: {name}"));
            let ns = Namespace::new(&format!("lockstep-{wait}")).map_err(|e| e.to_string())?;
            let daemon = DaemonSpec {
                rate_hz: 1000,
                budget_us: BUDGET_US,
                ..self.spec("on-state", wait)
            };
            let pair = self.pair_spec(&ns, daemon, scaling_dir, &format!("lockstep-{wait}"));
            let outcome = run_pairs(
                &self.bins,
                std::slice::from_ref(&pair),
                PlantMode::Lockstep,
                lockstep_sim,
            )
            .and_then(|runs| {
                let line = runs
                    .first()
                    .map(|r| r.plant_line.clone())
                    .unwrap_or_default();
                parse_lockstep(&line)
                    .ok_or(format!("no lockstep line in the plant's output: {line:?}"))
            });
            lockstep.push(LockstepRow {
                name: name.into(),
                outcome,
            });
        }
        self.progress.row("scaling: in-process simulator");
        lockstep.push(LockstepRow {
            name: "in-process (balance_plant::closed_loop::run, AHSMC, paper-nominal 20 s)".into(),
            outcome: in_process_loop(&config_file("scenarios/paper-nominal.toml")),
        });
        Ok(lockstep)
    }
}

fn cpu_text(cpu: Option<usize>) -> String {
    cpu.map(|c| c.to_string()).unwrap_or_else(|| "any".into())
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
