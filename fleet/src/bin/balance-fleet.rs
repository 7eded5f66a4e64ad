//! `balance-fleet`: the desk's side of the fleet. `list` is what `balancectl fleet` shows
//! (balancectl runs this binary, so the daemon's package links no network stack); `disarm`
//! asks one robot's bridge to disarm it; `router` is the desk's zenoh router the robots
//! connect to.

use std::io::Write as _;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use balance_foxglove::fleet_session::{self as session, Role, SessionArgs};
use balance_zenoh::desk::{self, FleetWatch};
use clap::{Parser, Subcommand};

/// Every robot of a fleet, from one desk
#[derive(Parser, Debug)]
#[command(name = "balance-fleet", version)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// List every robot this desk can see: name, alive or gone, mode, fault, deadline
    /// misses, end-to-end p99, last seen.
    List {
        #[command(flatten)]
        session: SessionArgs,
        /// One JSON object instead of the table.
        #[arg(long)]
        json: bool,
        /// How long to listen before printing, ms: telemetry comes at 10 Hz, a status query
        /// answers at once.
        #[arg(long, value_name = "MS", default_value_t = 1500)]
        listen_ms: u64,
        /// Keep printing the listing every second (a JSON line each with --json); a robot
        /// whose liveliness ends stays listed as gone.
        #[arg(long)]
        follow: bool,
    },
    /// Ask one robot's bridge to disarm it (mutual TLS and the robot's access control must
    /// allow this desk); prints the daemon's verdict.
    Disarm {
        /// The robot to disarm.
        robot: String,
        #[command(flatten)]
        session: SessionArgs,
        /// How long to wait for the verdict, ms.
        #[arg(long, value_name = "MS", default_value_t = 3000)]
        timeout_ms: u64,
    },
    /// Run the desk's zenoh router: robots connect to it, desk tools too.
    Router {
        #[command(flatten)]
        session: SessionArgs,
    },
}

fn main() -> ExitCode {
    balance_zenoh::main_of("balance-fleet", |cli: Cli| run(cli.command))
}

fn open(session: &SessionArgs, role: Role) -> Result<zenoh::Session, String> {
    session::open(session::config(session, role)?)
}

fn run(command: Command) -> Result<ExitCode, String> {
    match command {
        Command::List {
            session,
            json,
            listen_ms,
            follow,
        } => {
            let stop = balance_zenoh::stop_on_signals()?;
            let z = open(&session, Role::Desk)?;
            let watch = FleetWatch::start(&z)?;
            // A reader that goes away (`| head`) ends the listing, as it ends any filter.
            let print = |watch: &FleetWatch, first: bool| -> std::io::Result<()> {
                let now = Instant::now();
                let text = watch.with(|v| {
                    if json {
                        format!("{}\n", v.json(now))
                    } else if first {
                        v.table(now)
                    } else {
                        format!("\n{}", v.table(now))
                    }
                });
                let mut out = std::io::stdout().lock();
                out.write_all(text.as_bytes())?;
                out.flush()
            };
            sleep_unless(&stop, Duration::from_millis(listen_ms));
            let mut printed = print(&watch, true);
            while printed.is_ok() && follow && !stop.load(Ordering::Relaxed) {
                sleep_unless(&stop, Duration::from_secs(1));
                printed = print(&watch, false);
            }
            match printed {
                Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => {
                    Err(format!("cannot write the listing: {e}"))
                }
                _ => Ok(ExitCode::SUCCESS),
            }
        }
        Command::Disarm {
            robot,
            session,
            timeout_ms,
        } => {
            let z = open(&session, Role::Desk)?;
            match desk::disarm(&z, &robot, Duration::from_millis(timeout_ms)) {
                Ok(answer) => {
                    println!("{answer}");
                    Ok(if answer["accepted"] == true {
                        ExitCode::SUCCESS
                    } else {
                        ExitCode::from(4)
                    })
                }
                Err(why) => {
                    eprintln!("balance-fleet: disarm {robot}: {why}");
                    Ok(ExitCode::from(3))
                }
            }
        }
        Command::Router { session } => {
            let stop = balance_zenoh::stop_on_signals()?;
            let config = session::config(&session, Role::Router)?;
            let listening = session::endpoints(&config, "listen/endpoints");
            let z = session::open(config)?;
            eprintln!(
                "balance-fleet: router {} listening on {listening:?}",
                z.zid()
            );
            while !stop.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(100));
            }
            Ok(ExitCode::SUCCESS)
        }
    }
}

fn sleep_unless(stop: &AtomicBool, total: Duration) {
    let end = Instant::now() + total;
    while !stop.load(Ordering::Relaxed) {
        let left = end.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return;
        }
        std::thread::sleep(left.min(Duration::from_millis(50)));
    }
}
