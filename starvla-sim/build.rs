//! Adds an rpath to libmujoco so that starvla-sim's binaries, tests (unit tests too) and examples
//! run without `LD_LIBRARY_PATH`: the folder `MUJOCO_DYNAMIC_LINK_DIR` (set by the workspace's
//! `.cargo/config.toml` to `.mujoco/lib`, filled by `setup.sh`) and `$ORIGIN` (a binary shipped
//! beside `libmujoco.so.3.17.0`, as on the GPU machine).
fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    let mut dirs = vec!["$ORIGIN".to_string()];
    if let Ok(dir) = std::env::var("MUJOCO_DYNAMIC_LINK_DIR") {
        dirs.insert(0, dir);
    }
    for dir in dirs {
        // Every linked target: `-bins`/`-tests`/`-examples` leave out the library's unit tests.
        println!("cargo::rustc-link-arg=-Wl,-rpath,{dir}");
    }
}
