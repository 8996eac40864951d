//! The `avs` binary, driven as a user would: every subcommand, bad input, faults, the soak.

mod bad_input;
mod bench;
#[path = "../binary/mod.rs"]
mod binary;
mod examples;
mod faults;
mod inspect;
mod live;
mod process;
mod render;
mod simulate;
mod slurm;
mod soak;
