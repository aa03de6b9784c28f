//! One module per subcommand.

pub mod actor;
pub mod bench;
pub mod bench_data;
pub mod bench_fleet;
pub mod bench_fuzz;
pub mod bench_net;
pub mod bench_processes;
pub mod bench_sac;
pub mod config;
pub mod detector;
pub mod detector_eval;
pub mod eval;
pub mod in_process;
pub mod learner;
pub mod replay;
pub mod report;
pub mod sim;
pub mod sim_dataset;
pub mod sim_pick_place;
pub mod status;
pub mod train;
