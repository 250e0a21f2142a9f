use clap::Parser;
use fibernet::cli::{Cli, Command};

fn main() {
    let cli = Cli::parse();
    let code = match cli.command {
        Command::Solve { spec } => fibernet::cli::solve(&spec),
        Command::Serve(args) => fibernet::service::serve(&args),
    };
    std::process::exit(code);
}
