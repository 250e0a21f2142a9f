//! The `fibernet` command line (CONTRACT.md): `solve`, `sweep`, `serve`, `bench`.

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
        /// Also write the pictures (strain map, clusters, plots) as SVG
        /// files into this directory.
        #[arg(long, value_name = "DIR")]
        svg: Option<std::path::PathBuf>,
        /// With --svg: also write each picture as PNG (`NAME.png` beside
        /// `NAME.svg`; rasterised in-process with an embedded font).
        #[arg(long, requires = "svg")]
        png: bool,
    },
    /// Run a sweep spec (base scene + axes, explicit scenes, interaction
    /// map) in-process and print the sweep result JSON on stdout.
    Sweep {
        /// Sweep spec: a JSON file, or `-` for stdin.
        spec: String,
        /// Print the rows as CSV instead of JSON.
        #[arg(long)]
        csv: bool,
        /// With --csv: print the ensembles (mean, std, count over seeds).
        #[arg(long, requires = "csv")]
        ensembles: bool,
    },
    /// Run the HTTP job service.
    Serve(crate::service::ServeArgs),
    /// The speed-against-error report: every solver on the standard scenes,
    /// Newton scaling, the hard cases (writes bench.md, bench.json,
    /// time_vs_error.svg).
    Bench {
        /// A small subset that runs in under a minute.
        #[arg(long)]
        quick: bool,
        /// Output directory.
        #[arg(long, default_value = "bench")]
        out: std::path::PathBuf,
        /// Repeats per measurement (default 3; 1 with --quick).
        #[arg(long)]
        repeats: Option<usize>,
        /// Wall budget in seconds of each cg/fire run on the standard scenes
        /// (default 15; 2 with --quick). Raise it to see how long cg and
        /// fire take to reach 1e-10 on the diluted scenes.
        #[arg(long, value_parser = positive_seconds, allow_hyphen_values = true)]
        budget: Option<f64>,
        /// Longest wall budget in seconds of a cg/fire run on a standard
        /// scene: each such run may go on until it is 150x slower than
        /// newton there, if that fits in this (default 60; 2 with --quick).
        /// Raise it to measure the ratio on the near-rigid scenes, where
        /// newton takes seconds.
        #[arg(long, value_parser = positive_seconds, allow_hyphen_values = true)]
        long_budget: Option<f64>,
        /// Internal: run one measurement job (JSON) and print its measure.
        #[arg(long, hide = true)]
        one: Option<String>,
        /// Re-render bench.md and time_vs_error.svg from an existing
        /// bench.json into --out, without measuring.
        #[arg(long)]
        render: Option<std::path::PathBuf>,
    },
}

/// A finite, positive number of seconds (at most a day).
fn positive_seconds(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v > 0.0 && v <= 86_400.0 => Ok(v),
        _ => Err(format!("{s:?} is not a number of seconds in (0, 86400]")),
    }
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
    solve_with(arg, None, false)
}

/// Reads a spec argument and parses it; on failure prints the one-line
/// error (naming the field) on stderr and returns None (exit code 2).
fn read_parsed<T>(
    arg: &str,
    parse: impl Fn(&str) -> Result<T, crate::spec::SpecError>,
) -> Option<T> {
    let text = read_spec_text(arg)
        .map_err(|e| eprintln!("error: {e}"))
        .ok()?;
    parse(&text)
        .map_err(|e| {
            if e.field.is_empty() {
                eprintln!("error: {}", e.message);
            } else {
                eprintln!("error: field `{}`: {}", e.field, e.message);
            }
        })
        .ok()
}

/// `fibernet solve [--svg DIR [--png]]`: returns the process exit code.
/// Shows a progress bar on stderr when stderr is a terminal.
pub fn solve_with(arg: &str, svg: Option<&std::path::Path>, png: bool) -> i32 {
    let Some(spec) = read_parsed(arg, crate::spec::parse) else {
        return 2;
    };
    let out = match crate::render::progress::TermProgress::if_terminal() {
        Some(mut bar) => {
            let out = crate::scene::run(&spec, &mut bar);
            bar.finish();
            out
        }
        None => crate::scene::run(&spec, &mut crate::observer::NoObserver),
    };
    println!("{}", crate::scene::to_json(&out.result));
    if let Some(dir) = svg {
        let written = crate::render::job::docs_of_outcome(&out).and_then(|d| d.write_all(dir, png));
        match written {
            Ok(paths) => {
                for p in paths {
                    eprintln!("wrote {}", p.display());
                }
            }
            Err(e) => {
                eprintln!("error: cannot write pictures: {e}");
                return 1;
            }
        }
    }
    0
}

/// Reports a sweep's points on stderr as they finish.
struct SweepLog;

impl crate::study::StudyObserver for SweepLog {
    fn solve_progress(&mut self, _: &crate::observer::Progress) -> crate::observer::Flow {
        crate::observer::Flow::Continue
    }
    fn point_done(&mut self, p: &crate::study::StudyProgress) {
        eprintln!(
            "sweep: {}/{} points, {} solves done, {} reused",
            p.points_done, p.points, p.cache.solves_done, p.cache.cache_hits
        );
    }
}

/// `fibernet sweep SPEC [--csv [--ensembles]]`: returns the process exit code.
pub fn sweep(arg: &str, csv: bool, ensembles: bool) -> i32 {
    let Some(sweep) = read_parsed(arg, crate::study::parse) else {
        return 2;
    };
    // Every solve on one network shares its symbolic factorisation.
    crate::sparse::shared::share_symbolic(true);
    let out = crate::study::run(&sweep, &mut SweepLog);
    if csv && ensembles {
        print!("{}", crate::study::ensembles_csv(&out));
    } else if csv {
        print!("{}", crate::study::to_csv(&out));
    } else {
        println!("{}", crate::study::to_json(&out));
    }
    0
}
