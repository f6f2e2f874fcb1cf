//! Where an ALOHA transfer-cube episode goes wrong: runs a trained checkpoint (in process, on
//! this CPU, chunked as `starvla-sim eval --chunk C` does) or, without `--ckpt`, the scripted
//! expert on one seed, and prints every 10 steps the reward, the distance from the receiving
//! (left) gripper's finger to the cube, how far the left arm's joints moved over those 10 steps,
//! and the commanded left gripper.
//!
//!   cargo run --release -p starvla-sim --no-default-features --example aloha_handover_trace -- \
//!     --seed 1002 [--ckpt runs/vit-oft-aloha] [--size 112] [--chunk 10] [--steps 400]

use std::collections::VecDeque;
use std::path::PathBuf;

use starvla_sim::policy::{Controller, InProcess, Observation};
use starvla_sim::tasks::aloha::AlohaEnv;
use starvla_sim::tasks::{self, Env};
use starvla_sim::{Kind, Result, SimError};

fn arg(args: &[String], name: &str) -> Option<String> {
    args.iter().position(|a| a == name).and_then(|i| args.get(i + 1)).cloned()
}

fn number<T: std::str::FromStr>(args: &[String], name: &str, default: T) -> Result<T> {
    match arg(args, name) {
        Some(v) => v.parse().map_err(|_| SimError::Input(format!("{name}: `{v}` is not a number"))),
        None => Ok(default),
    }
}

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let seed: u64 = number(&args, "--seed", 1000)?;
    let size: usize = number(&args, "--size", 112)?;
    let chunk: usize = number(&args, "--chunk", 10)?;
    let mut env = AlohaEnv::new("AlohaTransferCube-v0")?;
    let steps: usize = number(&args, "--steps", env.info().horizon)?;
    let mut policy = arg(&args, "--ckpt").map(|d| InProcess::load(&PathBuf::from(d))).transpose()?;
    env.reset(seed)?;
    let mut cam = tasks::camera(&mut env, size, size)?;
    let info = env.info().clone();
    let finger = env.physics().id(Kind::Geom, "vx300s_left/10_left_gripper_finger")?;
    let cube = env.physics().id(Kind::Geom, "red_box")?;
    let mut queue: VecDeque<Vec<f32>> = VecDeque::new();
    let mut last_q = env.state();
    let mut closest = f64::INFINITY;
    println!("who: {}", if policy.is_some() { "checkpoint" } else { "expert" });
    println!("step reward finger-cube(cm) left-arm-moved(rad/10 steps) left-gripper-cmd cube-z(cm)");
    for t in 0..steps {
        let action = match policy.as_mut() {
            Some(p) => {
                if queue.is_empty() {
                    let image = tasks::observe(&mut env, &mut cam)?;
                    let state = env.state();
                    let obs = Observation { image: &image, state: &state, instruction: info.instruction, robot_tag: info.robot_tag };
                    queue.extend(p.predict(&obs)?.into_iter().take(chunk));
                }
                queue.pop_front().expect("filled above")
            }
            None => env.expert_action()?,
        };
        let step = env.step(&action)?;
        let p = env.physics();
        let d = distance(p.geom_xpos(finger), p.geom_xpos(cube));
        closest = closest.min(d);
        if (t + 1) % 10 == 0 || step.success {
            let q = env.state();
            let moved: f32 = q[..6].iter().zip(&last_q[..6]).map(|(a, b)| (a - b).powi(2)).sum::<f32>().sqrt();
            last_q = q;
            let z = env.physics().geom_xpos(cube)[2];
            println!("{:4} {:6} {:8.2} {:10.4} {:8.3} {:8.2}", t + 1, step.reward.unwrap_or(0.0), d * 100.0, moved, action[6], z * 100.0);
        }
        if step.success {
            println!("success at step {}", t + 1);
            break;
        }
    }
    println!("closest finger-cube distance: {:.2} cm", closest * 100.0);
    Ok(())
}
