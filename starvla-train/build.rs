//! With the `sim` feature the binary links libmujoco (through starvla-sim): the same rpath as
//! starvla-sim's own binaries (its build.rs), so `starvla-train` runs without `LD_LIBRARY_PATH`.
fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    if std::env::var_os("CARGO_FEATURE_SIM").is_none() {
        return;
    }
    let mut dirs = vec!["$ORIGIN".to_string()];
    if let Ok(dir) = std::env::var("MUJOCO_DYNAMIC_LINK_DIR") {
        dirs.insert(0, dir);
    }
    for dir in dirs {
        // Every linked target: `-bins`/`-tests` leave out the library's unit tests.
        println!("cargo::rustc-link-arg=-Wl,-rpath,{dir}");
    }
}
