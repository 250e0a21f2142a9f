use clap::Parser;
use fibernet::cli::{Cli, Command};

fn main() {
    let cli = Cli::parse();
    // The one-shot commands print results on stdout; their log (only when
    // asked for with RUST_LOG, e.g. `fibernet::newton=trace`) goes to stderr.
    if !matches!(cli.command, Command::Serve(_)) && std::env::var_os("RUST_LOG").is_some() {
        let _ = tracing_subscriber::fmt()
            .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
            .with_writer(std::io::stderr)
            .try_init();
    }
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
            long_budget,
            one,
            render,
        } => fibernet::bench::cli(
            quick,
            &out,
            repeats,
            (budget, long_budget),
            one.as_deref(),
            render.as_deref(),
        ),
    };
    std::process::exit(code);
}
