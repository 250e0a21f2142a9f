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

/// What fixes a result's numbers beyond its spec: the clean commit, the
/// build profile, and the CPU features the kernels dispatch on (faer's and
/// ours take other paths, with other roundings, without AVX2, FMA or
/// AVX-512). None when the commit is unknown or dirty: then nothing says
/// which code made a result, and none is served again (`service`'s reuse).
pub fn build_key() -> Option<String> {
    build_key_of(COMMIT)
}

fn build_key_of(commit: Option<&str>) -> Option<String> {
    let commit = commit.filter(|c| !c.ends_with("-dirty"))?;
    let profile = if cfg!(debug_assertions) {
        "debug"
    } else {
        "release"
    };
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
    Some(format!("{VERSION} {commit} {profile} {cpu}"))
}

include!("commit_inputs.rs");

#[cfg(test)]
mod tests {
    #[test]
    fn only_a_clean_commit_names_a_build() {
        assert_eq!(super::build_key_of(None), None);
        assert_eq!(super::build_key_of(Some("0123456789ab-dirty")), None);
        let key = super::build_key_of(Some("0123456789ab")).unwrap();
        let profile = if cfg!(debug_assertions) {
            "debug"
        } else {
            "release"
        };
        assert!(
            key.starts_with(&format!("{} 0123456789ab {profile} ", super::VERSION)),
            "{key}"
        );
        assert!(
            key.ends_with(std::env::consts::ARCH) || key.contains('+'),
            "{key}"
        );
    }
}
