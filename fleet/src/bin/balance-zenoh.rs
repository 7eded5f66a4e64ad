//! `balance-zenoh`: publishes one robot's daemon on zenoh (see the crate's docs and the
//! README's "A fleet from one desk").

use std::process::ExitCode;

use balance_client::usage::IpcArgs;
use balance_foxglove::fleet_session::SessionArgs;
use balance_zenoh::bridge::{self, BridgeSettings};
use clap::Parser;

/// Publish a robot's telemetry, state and transitions on zenoh; nothing received moves the robot
#[derive(Parser, Debug)]
#[command(name = "balance-zenoh", version)]
struct Args {
    /// Robot whose daemon to publish (the daemon's `robot_name`); also the key
    /// `balanced/<robot>/…` on zenoh.
    #[arg(long, value_name = "NAME", default_value = "sim")]
    robot_name: String,
    #[command(flatten)]
    ipc: IpcArgs,
    #[command(flatten)]
    session: SessionArgs,
    /// Cycles per second on `balanced/<robot>/state`, at most the daemon's 1000.
    #[arg(long, value_name = "HZ", default_value_t = 50.0)]
    state_hz: f64,
    /// Serve `balanced/<robot>/disarm`. Refused unless the zenoh config is TLS only, with
    /// mutual TLS and an access-control rule naming the clients that may disarm.
    #[arg(long)]
    allow_disarm: bool,
    /// State and telemetry items queued for zenoh before the oldest is dropped.
    #[arg(long, value_name = "N", default_value_t = 256)]
    queue: usize,
}

fn main() -> ExitCode {
    balance_zenoh::main_of("balance-zenoh", |args: Args| {
        let stop = balance_zenoh::stop_on_signals()?;
        let settings = BridgeSettings {
            robot: args.robot_name.clone(),
            ipc: args.ipc.settings(),
            session: args.session,
            state_hz: args.state_hz,
            allow_disarm: args.allow_disarm,
            queue_capacity: args.queue,
        };
        bridge::run(&settings, &stop)?;
        Ok(ExitCode::SUCCESS)
    })
}
