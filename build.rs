//! Records the commit the binary is built from (`FIBERNET_COMMIT`), so a
//! result or a bench run names its code even when it runs outside the
//! checkout; `<commit>-dirty` when the binary's inputs ([`COMMIT_INPUTS`]) differ
//! from it (edited, or new and untracked), since the commit alone would
//! then name other numbers. No git or no repository (a Docker build):
//! nothing is set.
//!
//! Also records what fixes the numbers exactly, git or not
//! (`FIBERNET_SOURCE`): a SHA-256 of the inputs' contents, with the
//! compiler's version, the target and the profile. The service serves a
//! job from an earlier solve only when this (and the CPU) is the same.

use std::path::{Path, PathBuf};
use std::process::Command;

use sha2::{Digest, Sha256};

include!("src/commit_inputs.rs");

/// Every file under `p`, recursively.
fn files(p: &Path, out: &mut Vec<PathBuf>) {
    if p.is_dir() {
        let mut entries: Vec<_> = std::fs::read_dir(p)
            .expect("readable input directory")
            .map(|e| e.expect("readable entry").path())
            .collect();
        entries.sort();
        for e in entries {
            files(&e, out);
        }
    } else if p.is_file() {
        out.push(p.to_path_buf());
    }
}

/// The inputs' contents (each path, its length, its bytes, in path order),
/// the compiler, the target and the profile, hashed.
fn source_key() -> String {
    let mut paths = Vec::new();
    for input in COMMIT_INPUTS {
        files(Path::new(input), &mut paths);
    }
    paths.sort();
    let mut h = Sha256::new();
    for p in &paths {
        let bytes = std::fs::read(p).expect("readable input file");
        h.update(p.to_string_lossy().as_bytes());
        h.update([0]);
        h.update((bytes.len() as u64).to_le_bytes());
        h.update(&bytes);
    }
    let rustc = std::env::var("RUSTC").unwrap_or_else(|_| "rustc".into());
    let version = Command::new(rustc)
        .arg("--version")
        .output()
        .ok()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_default();
    let digest: String = h.finalize()[..8]
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    format!(
        "{digest} ({version}, {}, {})",
        std::env::var("TARGET").unwrap_or_default(),
        std::env::var("PROFILE").unwrap_or_default()
    )
}

fn main() {
    for input in COMMIT_INPUTS {
        if Path::new(input).exists() {
            println!("cargo:rerun-if-changed={input}");
        }
    }
    println!("cargo:rustc-env=FIBERNET_SOURCE={}", source_key());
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
