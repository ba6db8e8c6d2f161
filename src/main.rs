//! `kinevo`: the one command-line tool. It parses arguments and calls the libraries; every
//! command lives in `cli/`, the figures it draws in `figures.rs`, the replay page in `viewer/`.

mod cli;
mod figures;
mod logging;
mod output;
mod viewer;

use std::process::ExitCode;

use clap::Parser;

/// The allocator: a commit allocates a record per individual and trial, and the service a buffer
/// per call: with mimalloc `kinevo bench service` serves about 8 % more jobs a second than with
/// glibc's malloc.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    let args = cli::Cli::parse();
    logging::init(&args.log);
    let runtime = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("error: cannot start the async runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    match runtime.block_on(cli::dispatch(args.command)) {
        Ok(code) => code,
        Err(e) => {
            // One line with the whole chain; no backtrace for a user's mistake, even with
            // RUST_BACKTRACE set.
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
