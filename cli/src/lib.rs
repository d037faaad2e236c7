//! The `spoolbench` command line and what only it does: one module per subcommand (`sim`, `can`,
//! `report`, `test`, `run`, `demo`, `ctl`, `characterise`), the test plans, the plots and the HTML
//! report.
//!
//! It drives the bench through the daemon's API and orchestration (`daemon::bench`), the offline
//! simulation through `sim`, and reads run logs with `mcap-log`; each subcommand module has its
//! own `Args` and `run`.

pub mod app;
pub mod axis_flag;
pub mod can;
pub mod characterise;
pub mod ctl;
pub mod demo;
pub mod demo_axes;
pub mod demo_table;
pub mod figures;
pub mod plots;
pub mod replay;
pub mod report;
pub mod report_axes;
pub mod report_csv;
pub mod report_device;
pub mod report_html;
pub mod run;
pub mod sim;
pub mod sim_axes;
pub mod sim_effects;
pub mod test;
pub mod testplan;
pub mod timing_from;
pub mod timing_from_canopen;
