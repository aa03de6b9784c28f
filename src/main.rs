//! `armada`: one binary, a subcommand per role or tool. See `armada --help`.

mod action_log;
mod cli;
mod commands;
mod episode_log;
mod plots;
mod png;
mod process;
mod qmap_picture;
mod smoke;
mod train_stats;

use clap::Parser;
use cli::{Cli, Command};

fn main() {
    smoke::start();
    let cli = Cli::parse();
    process::configure_compute(&cli.common);
    process::init_logging();
    let result = match &cli.command {
        Command::Train(a) => commands::train::run(&cli.common, a),
        Command::Learner(a) => commands::learner::run(&cli.common, a),
        Command::Actor(a) => commands::actor::run(&cli.common, a),
        Command::Eval(a) => commands::eval::run(&cli.common, a),
        Command::Report(a) => commands::report::run(&cli.common, a),
        Command::Replay(a) => commands::replay::run(&cli.common, a),
        Command::Config(a) => commands::config::run(&cli.common, a),
        Command::Bench(a) => commands::bench::run(&cli.common, a),
        Command::Status(a) => commands::status::run(&cli.common, a),
        Command::Sim(a) => commands::sim::run(&cli.common, a),
        Command::Detector(a) => commands::detector::run(&cli.common, a),
        Command::BenchSink(a) => commands::bench::sink(&cli.common, a),
    };
    if let Err(e) = result {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
