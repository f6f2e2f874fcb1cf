//! The LIBERO venv's interpreter for the tests that drive the official suites (included by
//! `#[path]` from starvla-serve's and starvla-data's tests): `$STARVLA_LIBERO_PYTHON`, else
//! `<workspace>/examples/libero/.venv/bin/python`.

use std::path::{Path, PathBuf};
use std::process::Command;

/// The interpreter, or `None` (printed as SKIPPED) when the default venv is absent. An explicit
/// `STARVLA_LIBERO_PYTHON` that does not exist, or a venv that cannot import the suites, fails.
pub fn libero_python() -> Option<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf();
    let explicit = std::env::var_os("STARVLA_LIBERO_PYTHON").map(PathBuf::from);
    let py = explicit.clone().unwrap_or_else(|| root.join("examples/libero/.venv/bin/python"));
    if !py.exists() {
        if explicit.is_some() {
            panic!("STARVLA_LIBERO_PYTHON={} does not exist", py.display());
        }
        eprintln!("SKIPPED: no LIBERO venv at {} (create it with `bash examples/libero/setup.sh`)", py.display());
        return None;
    }
    // What examples/libero/setup.sh checks.
    let imports = "import libero.libero.benchmark, libero.libero.envs, robosuite, mujoco, msgpack, websockets, PIL, pyarrow, cv2";
    let out = Command::new(&py).args(["-c", imports]).output().unwrap();
    assert!(out.status.success(), "{} cannot import LIBERO: rerun `bash examples/libero/setup.sh`\n{}", py.display(), String::from_utf8_lossy(&out.stderr));
    Some(py)
}
