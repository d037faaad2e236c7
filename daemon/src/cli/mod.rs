//! One module per `spoolbench` subcommand; each has its own `Args` and `run`.

pub mod can;
pub mod ctl;
pub mod demo;
pub mod plots;
pub mod report;
pub mod run;
pub mod sim;
pub mod test;
