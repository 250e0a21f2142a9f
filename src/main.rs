use clap::Parser;
use fibernet::cli::{Cli, Command};

fn main() {
    let cli = Cli::parse();
    let code = match cli.command {
        Command::Solve { spec } => fibernet::cli::solve(&spec),
    };
    std::process::exit(code);
}
