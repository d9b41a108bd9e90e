//! Embeds the commit the `aeronav` binary was built from (`AERONAV_BUILD_COMMIT`), so that a
//! training manifest names the code that trained, not whatever the working tree holds when the
//! run ends (a run outlives commits). "+dirty" when tracked files differed from that commit at
//! build time; "unknown" outside a git checkout.

use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

fn main() {
    let commit = match (
        git(&["rev-parse", "HEAD"]),
        git(&["status", "--porcelain", "--untracked-files=no"]),
    ) {
        (Some(c), Some(st)) if st.is_empty() => c,
        (Some(c), _) => format!("{c}+dirty"),
        _ => "unknown".into(),
    };
    println!("cargo:rustc-env=AERONAV_BUILD_COMMIT={commit}");
    // A commit moves the branch ref and rewrites the index; an edit to a source of the binary
    // makes "+dirty" true (directories: cargo reruns on any file's change beneath them). The
    // git files are located through git itself: in a linked worktree `.git` is a file, and a
    // watch on `.git/HEAD` there would silently never fire (a stale commit in the manifests).
    let mut watched: Vec<String> = ["HEAD", "index"]
        .iter()
        .filter_map(|f| git(&["rev-parse", "--git-path", f]))
        .collect();
    if let Some(r) = git(&["symbolic-ref", "-q", "HEAD"]) {
        watched.extend(git(&["rev-parse", "--git-path", &r]));
    }
    watched.extend(
        [
            "src",
            "fsw/src",
            "gnc/src",
            "models/src",
            "stack/src",
            "sim_harness/src",
            "report/src",
            "train/src",
            "Cargo.lock",
        ]
        .map(String::from),
    );
    for p in watched {
        if std::path::Path::new(&p).exists() {
            println!("cargo:rerun-if-changed={p}");
        }
    }
}
