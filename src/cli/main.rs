//! The `mrgnet` command line: parses the arguments and dispatches to one module per command.

use std::process::ExitCode;

use clap::Parser;

#[macro_use]
mod out;
mod args;
mod bench;
mod bench_streams;
mod common;
mod compare;
mod eval;
mod info;
mod live;
mod predict;
mod stream;

use args::{BenchWhat, Cli, Command};

fn main() -> ExitCode {
    let cli = Cli::parse();
    if matches!(
        cli.command,
        Command::Stream(_)
            | Command::Bench {
                what: BenchWhat::Stream(_)
            }
    ) {
        common::inline_software_compute();
    }
    mrgnet::io::read::set_max_input_mib(cli.max_input_mib);
    let opts = common::options(&cli);
    let result = match &cli.command {
        Command::Info => info::info(&opts),
        Command::Bench {
            what: BenchWhat::Kernels { runs, json },
        } => bench::bench_kernels(&opts, *runs, *json),
        Command::Bench {
            what: BenchWhat::Stage(a),
        } => bench::bench_stage(&opts, a),
        Command::Bench {
            what: BenchWhat::Stream(a),
        } => bench::bench_stream(&opts, a),
        Command::Stream(a) => stream::stream_cmd(&opts, a),
        Command::Demo(a) => predict::demo_cmd(&opts, a),
        Command::Predict(a) => predict::predict_cmd(&opts, a),
        Command::Eval(a) => eval::eval_cmd(&opts, a),
        Command::Compare(a) => compare::compare_cmd(&opts, a),
    };
    // A reader that went away (`| head`) ends the output, not the run; any other failure to
    // write standard output is an error, after the files are written.
    let result = result.and_then(|()| match out::failure() {
        Some(e) => Err(mrgnet::Error::io("stdout", "write", &e)),
        None => Ok(()),
    });
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            note!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
