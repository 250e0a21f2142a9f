/// What the binary is built from: `build.rs` reruns when any of these
/// changes and marks the commit `-dirty` while git sees them changed.
/// Included by `build.rs` and by the library, so the tests check against
/// the same list.
pub const COMMIT_INPUTS: [&str; 6] = [
    "src",
    "assets",
    "migrations",
    "Cargo.toml",
    "Cargo.lock",
    "build.rs",
];
