//! fibernet: force transmission in elastic fiber networks.
//!
//! The physics core (`lattice`, `energy`, `hinge`, `sparse`, `solver`, `scene`,
//! `analysis`) is pure and synchronous: it knows nothing of HTTP, SQL or
//! async. The service (`service`), the command line (`cli`), the pictures
//! (`render`) and the benchmark (`bench`) sit on top of it.

// Numerical kernels index several arrays by one node/dof index; iterator
// chains would hide that. `!(x > 0.0)` is deliberate: it is true for NaN.
#![allow(
    clippy::needless_range_loop,
    clippy::neg_cmp_op_on_partial_ord,
    clippy::too_many_arguments
)]

pub mod analysis;
pub mod bench;
pub mod cli;
pub mod energy;
mod factor;
pub mod hinge;
pub mod lattice;
pub mod observer;
pub mod ordering;
mod pair;
pub mod placement;
pub mod render;
pub mod scene;
pub mod service;
pub mod solver;
pub mod sparse;
pub mod spec;
pub mod study;
mod supernodal;

/// The code version recorded with every result.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");

/// The commit the binary was built from (12 hex digits; `build.rs`), with
/// `-dirty` appended when its sources differed from that commit; None when
/// built outside a git checkout. The version alone does not change with
/// every commit that changes numbers; this does.
pub const COMMIT: Option<&str> = option_env!("FIBERNET_COMMIT");

/// What fixes a result's numbers exactly beyond its spec, git or not
/// (`build.rs`): a hash of the sources' contents, the compiler, target and
/// profile.
pub const SOURCE: &str = env!("FIBERNET_SOURCE");

/// [`SOURCE`] with the CPU features the kernels dispatch on (faer's and
/// ours take other paths, with other roundings, without AVX2, FMA or
/// AVX-512): the service serves a job from an earlier solve only when
/// this is the same (same spec, same build => same numbers).
pub fn build_key() -> String {
    let mut cpu = std::env::consts::ARCH.to_string();
    #[cfg(target_arch = "x86_64")]
    for (name, has) in [
        ("avx2", std::arch::is_x86_feature_detected!("avx2")),
        ("fma", std::arch::is_x86_feature_detected!("fma")),
        ("avx512f", std::arch::is_x86_feature_detected!("avx512f")),
    ] {
        if has {
            cpu.push('+');
            cpu.push_str(name);
        }
    }
    format!("{VERSION} {SOURCE} {cpu}")
}

include!("commit_inputs.rs");

#[cfg(test)]
mod tests {
    #[test]
    fn the_build_key_names_the_sources_profile_and_cpu() {
        let key = super::build_key();
        let digest = super::SOURCE.split(' ').next().unwrap();
        assert_eq!(digest.len(), 16, "{key}");
        assert!(digest.bytes().all(|b| b.is_ascii_hexdigit()), "{key}");
        let profile = if cfg!(debug_assertions) {
            "debug"
        } else {
            "release"
        };
        assert!(super::SOURCE.contains("rustc "), "{key}");
        assert!(super::SOURCE.ends_with(&format!(", {profile})")), "{key}");
        assert!(
            key.starts_with(&format!("{} {}", super::VERSION, super::SOURCE)),
            "{key}"
        );
        assert!(key.contains(std::env::consts::ARCH), "{key}");
    }
}
