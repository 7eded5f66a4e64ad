//! `balance-zenoh`: the fleet over zenoh. Every robot computer runs the bridge
//! ([`bridge`], binary `balance-zenoh`) beside its daemon; the desk runs `balance-fleet`
//! (a router, the fleet listing `balancectl fleet` shows, and the remote disarm) and
//! `balance-foxglove --zenoh`.
//!
//! The bridge reads the daemon through `balance-client`, as the Foxglove bridge does: there is
//! no iceoryx2 tunnel for 0.10, and a reader of the public services can do nothing a monitor
//! could not. It links neither the daemon nor the control math, and the daemon links no
//! network stack: a robot whose bridge or network fails keeps balancing.
//!
//! Keys and the attachment are [`balance_client::fleet`]'s; the state and transition messages
//! are the Foxglove topics' ([`balance_foxglove::topics`]) and the session is
//! [`balance_foxglove::fleet_session`], as `balance-foxglove --zenoh` opens it; the telemetry object is
//! `balancectl status --json`'s ([`balance_client::status_report`]). So no fleet reader needs
//! a definition of its own.

pub mod bridge;
pub mod desk;
pub mod queue;
pub mod remote;

use std::process::ExitCode;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use balance_client::usage::clap_error_line;

/// A fleet binary's whole `main`: parses the command line as `program`'s (a usage error is one
/// line and exit code 2, as for every clap binary of the workspace), quiets zenoh's log to
/// errors unless `RUST_LOG` asks for more, and runs `run`; its error is printed as
/// `program: message`, exit code 1.
pub fn main_of<Cli: clap::Parser>(
    program: &str,
    run: impl FnOnce(Cli) -> Result<ExitCode, String>,
) -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            eprintln!("{program}: {}", clap_error_line(e, program));
            return ExitCode::from(2);
        }
    };
    zenoh::init_log_from_env_or("error");
    match run(cli) {
        Ok(code) => code,
        Err(message) => {
            eprintln!("{program}: {message}");
            ExitCode::FAILURE
        }
    }
}

/// A flag SIGINT and SIGTERM set, for a fleet process's loop to poll: the handler only sets
/// it, so the process ends between two steps (a bridge drains its queues, a listing prints).
pub fn stop_on_signals() -> Result<Arc<AtomicBool>, String> {
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop))
            .map_err(|e| format!("cannot handle signal {signal}: {e}"))?;
    }
    Ok(stop)
}
