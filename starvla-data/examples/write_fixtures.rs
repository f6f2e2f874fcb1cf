//! Rewrites the writer's committed fixtures `fixtures/lerobot/written` (AV1 cameras) and
//! `written_png` (PNG `image` cameras) with the recording the tests read back
//! (`tests/common/written.rs`). Then regenerate lerobot's reads of them with
//! `python fixtures/lerobot/make_fixtures.py --written` and run `cargo test -p starvla-data`.
//!
//! `cargo run -p starvla-data --example write_fixtures [-- FIXTURES_DIR]`

#[path = "../tests/common/written.rs"]
mod written;

use std::path::PathBuf;

use starvla_data::lerobot::writer::VideoCodec;

fn main() {
    let dir = std::env::args().nth(1).map(PathBuf::from).unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fixtures/lerobot"));
    for (name, codec) in [("written", VideoCodec::Av1), ("written_png", VideoCodec::Png)] {
        let root = dir.join(name);
        if root.exists()
            && let Err(e) = std::fs::remove_dir_all(&root)
        {
            eprintln!("write_fixtures: removing {}: {e}", root.display());
            std::process::exit(1);
        }
        written::write_demo(&root, codec);
        println!("wrote {}", root.display());
    }
}
