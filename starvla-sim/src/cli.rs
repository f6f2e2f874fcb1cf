//! The `starvla-sim` command line.

use crate::error::{Result, SimError};

const USAGE: &str = "usage: starvla-sim <command> [options]
commands:
  tasks                                        list suites, tasks and their instructions
  render --task T --seed S --out img.png       render a task's camera after reset
  bench-render --task T --frames N             print rendering speed (frames/s)
  demo --task T --episodes N --out DIR         record scripted-expert demonstrations (LeRobot v3.0)
  eval --task T (--ckpt DIR | --server ws://HOST:PORT) --episodes N --out DIR
                                               closed-loop evaluation";

/// Runs one command; `args` excludes the program name.
pub fn run(args: Vec<String>) -> Result<()> {
    let Some(command) = args.first() else {
        println!("{USAGE}");
        return Ok(());
    };
    match command.as_str() {
        "-h" | "--help" | "help" => {
            println!("{USAGE}");
            Ok(())
        }
        other => Err(SimError::Input(format!("unknown command `{other}`\n{USAGE}"))),
    }
}
