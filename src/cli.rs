//! The `fibernet` command line (CONTRACT.md): `solve`, `serve`, `bench`.

use std::io::Read;

use clap::{Parser, Subcommand};

/// Force transmission in elastic fiber networks.
#[derive(Parser, Debug)]
#[command(name = "fibernet", version, about)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Solve one scene spec in-process and print the result JSON on stdout.
    Solve {
        /// Scene spec: a JSON file, or `-` for stdin.
        spec: String,
    },
    /// Run the HTTP job service.
    Serve(crate::service::ServeArgs),
}

/// Reads a spec argument: a path, or `-` for stdin.
pub fn read_spec_text(arg: &str) -> Result<String, String> {
    if arg == "-" {
        let mut s = String::new();
        std::io::stdin()
            .read_to_string(&mut s)
            .map_err(|e| format!("cannot read stdin: {e}"))?;
        Ok(s)
    } else {
        std::fs::read_to_string(arg).map_err(|e| format!("cannot read {arg}: {e}"))
    }
}

/// `fibernet solve`: returns the process exit code.
pub fn solve(arg: &str) -> i32 {
    let text = match read_spec_text(arg) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("error: {e}");
            return 2;
        }
    };
    let spec = match crate::spec::parse(&text) {
        Ok(s) => s,
        Err(e) => {
            if e.field.is_empty() {
                eprintln!("error: {}", e.message);
            } else {
                eprintln!("error: field `{}`: {}", e.field, e.message);
            }
            return 2;
        }
    };
    let out = crate::scene::run(&spec, &mut crate::observer::NoObserver);
    println!("{}", crate::scene::to_json(&out.result));
    0
}
