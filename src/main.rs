use clap::Parser;
use fibernet::cli::{Cli, Command};

fn main() {
    let cli = Cli::parse();
    let code = match cli.command {
        Command::Solve { spec, svg, png } => fibernet::cli::solve_with(&spec, svg.as_deref(), png),
        Command::Sweep {
            spec,
            csv,
            ensembles,
        } => fibernet::cli::sweep(&spec, csv, ensembles),
        Command::Serve(args) => fibernet::service::serve(&args),
        Command::Bench {
            quick,
            out,
            repeats,
            budget,
            one,
            render,
        } => fibernet::bench::cli(
            quick,
            &out,
            repeats,
            budget,
            one.as_deref(),
            render.as_deref(),
        ),
    };
    std::process::exit(code);
}
