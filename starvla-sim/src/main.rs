//! `starvla-sim`: see [`starvla_sim::cli`].
fn main() {
    if let Err(e) = starvla_sim::cli::run(std::env::args().skip(1).collect()) {
        eprintln!("starvla-sim: {e}");
        std::process::exit(1);
    }
}
