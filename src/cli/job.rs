//! What the command line needs of a job: its subcommand's flags, its `--help` line and how it
//! runs. The registry lists the jobs; the binary makes their subcommands from it.

use clap::{Args, FromArgMatches};

use super::Failure;
use crate::jobs::Job;

/// A job's subcommand, `magtensor <Job::NAME>`: its flags and how it runs. The registry gives
/// the command line its job subcommands from these (`main.rs` makes them from the registry).
pub trait CliJob: Job {
    /// Its flags.
    type Args: Args + FromArgMatches;
    /// What `magtensor --help` says of it.
    const ABOUT: &'static str;
    /// Run it.
    fn run(args: &Self::Args) -> Result<(), Failure>;
}
