//! One module per subcommand.

pub mod bench;
pub mod config;
pub mod replay;
pub mod sim;
pub mod status;
