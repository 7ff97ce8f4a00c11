//! Embeds the git commit the binary was built from as `HSSV_GIT_COMMIT` (reports and
//! `/metrics` carry it). It lives in this report crate, above the physics and the loop, so a
//! new commit rebuilds only the crates that print it: `HSSV_GIT_COMMIT` from the environment if set, else `git rev-parse
//! HEAD` (with `-dirty` when the work tree had changes when this crate was built), else
//! "unknown" (no git, a tarball).

use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok().filter(|o| o.status.success())?;
    Some(String::from_utf8_lossy(&out.stdout).trim().to_string())
}

fn main() {
    println!("cargo:rerun-if-env-changed=HSSV_GIT_COMMIT");
    let commit = std::env::var("HSSV_GIT_COMMIT").ok().filter(|c| !c.is_empty()).or_else(|| {
        let head = git(&["rev-parse", "HEAD"])?;
        // Rebuild when HEAD moves: the HEAD file and the branch it points at. Not on the
        // index, which any `git status` rewrites: that rebuilt every crate after each one.
        if let Some(p) = git(&["rev-parse", "--git-path", "HEAD"]) {
            println!("cargo:rerun-if-changed={p}");
        }
        if let Some(branch) = git(&["symbolic-ref", "-q", "HEAD"])
            && let Some(p) = git(&["rev-parse", "--git-path", &branch])
        {
            println!("cargo:rerun-if-changed={p}");
        }
        // `-dirty` as of this build of the crate (it is not rebuilt for an edit elsewhere);
        // no optional locks, so this `git status` does not rewrite the index either.
        let dirty = git(&["--no-optional-locks", "status", "--porcelain", "--untracked-files=no"])
            .is_some_and(|s| !s.is_empty());
        Some(if dirty { format!("{head}-dirty") } else { head })
    });
    println!("cargo:rustc-env=HSSV_GIT_COMMIT={}", commit.unwrap_or_else(|| "unknown".into()));
}
