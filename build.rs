//! Records the commit the binary is built from (`FIBERNET_COMMIT`), so a
//! result or a bench run names its code even when it runs outside the
//! checkout; `<commit>-dirty` when the binary's inputs ([`COMMIT_INPUTS`]) differ
//! from it (edited, or new and untracked), since the commit alone would
//! then name other numbers. No git or no repository (a Docker build):
//! nothing is set.

use std::path::Path;
use std::process::Command;

include!("src/commit_inputs.rs");

fn main() {
    for input in COMMIT_INPUTS {
        if Path::new(input).exists() {
            println!("cargo:rerun-if-changed={input}");
        }
    }
    let git = Path::new(".git");
    // A commit moves the branch's ref (loose or packed); a checkout moves
    // HEAD. Only files that exist are watched: a missing one would make
    // cargo rerun this on every build.
    let head = git.join("HEAD");
    if head.is_file() {
        println!("cargo:rerun-if-changed={}", head.display());
        if let Ok(h) = std::fs::read_to_string(&head) {
            if let Some(r) = h.trim().strip_prefix("ref: ") {
                let loose = git.join(r);
                if loose.is_file() {
                    println!("cargo:rerun-if-changed={}", loose.display());
                }
            }
        }
        let packed = git.join("packed-refs");
        if packed.is_file() {
            println!("cargo:rerun-if-changed={}", packed.display());
        }
    }
    let commit = Command::new("git")
        .args(["rev-parse", "--short=12", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .filter(|c| !c.is_empty());
    if let Some(c) = commit {
        let dirty = Command::new("git")
            .args(["status", "--porcelain", "--"])
            .args(COMMIT_INPUTS)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .is_some_and(|o| !o.stdout.is_empty());
        let mark = if dirty { "-dirty" } else { "" };
        println!("cargo:rustc-env=FIBERNET_COMMIT={c}{mark}");
    }
}
