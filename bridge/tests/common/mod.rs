//! What the bridge's test binaries share: the workspace, the independent peers' Python, and
//! private network namespaces for anything that starts a DDS participant.

#![allow(dead_code)] // Each test binary uses its own part.

use std::path::{Path, PathBuf};
use std::process::Command;

/// The workspace root.
pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The Python that runs the independent peers (`scripts/setup` makes it).
pub fn python() -> PathBuf {
    let venv = workspace().join(".venv/bin/python");
    assert!(
        venv.exists(),
        "{} is missing: run scripts/setup (it installs bridge/peers/requirements.txt)",
        venv.display()
    );
    venv
}

/// A `sh -c` command line run in its own network namespace with only loopback up, from the
/// workspace root, under a 120 s timeout.
pub fn namespaced(script: &str) -> Command {
    let mut command = Command::new("timeout");
    command
        .args(["120", "unshare", "--map-root-user", "--net", "sh", "-c"])
        .arg(format!("set -e; ip link set lo up; {script}"))
        .current_dir(workspace());
    command
}

/// Runs `script` as [`namespaced`] does, to its end.
pub fn in_namespace(script: &str) -> std::process::Output {
    namespaced(script)
        .output()
        .expect("unshare (util-linux; root, or unprivileged user namespaces) and ip (iproute2)")
}
