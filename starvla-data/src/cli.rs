//! The `starvla-data` command line (the binary is a thin `main` over [`run`]):
//!
//! ```text
//! starvla-data info DIR                          JSON: version, fps, episodes, frames, features
//! starvla-data stats DIR... [--out FILE] [--tag T] [--binary-dims 6,7]
//!                                                dataset_statistics.json (stdout or FILE);
//!                                                several DIRs of one tag are merged
//! starvla-data verify DIR                        every problem with file and episode; exit 1 if any
//! starvla-data sample DIR --index N --out-dir D [--horizon T] [--delta-actions]
//!                                                the sample's images as PNG + sample.json
//! ```

use std::io::Write;
use std::path::{Path, PathBuf};

use serde_json::{Value, json};
use starvla_core::{Error, Result, RgbImage};

use crate::lerobot::{LeRobotDataset, Version};
use crate::sample::{SampleOptions, sample};
use crate::stats::{dataset_stats, merge_by_tag};
use crate::verify::verify;

const USAGE: &str = "usage: starvla-data info DIR | stats DIR... [--out FILE] [--tag TAG] [--binary-dims I,J] | verify DIR | sample DIR --index N --out-dir D [--horizon T] [--delta-actions]";

struct Args {
    positional: Vec<String>,
    flags: Vec<(String, Option<String>)>,
}

impl Args {
    fn parse(args: &[String], with_value: &[&str]) -> Result<Self> {
        let mut positional = Vec::new();
        let mut flags = Vec::new();
        let mut it = args.iter();
        while let Some(a) = it.next() {
            if let Some(name) = a.strip_prefix("--") {
                if with_value.contains(&name) {
                    let v = it.next().ok_or_else(|| Error::Input(format!("--{name} needs a value\n{USAGE}")))?;
                    flags.push((name.to_string(), Some(v.clone())));
                } else {
                    flags.push((name.to_string(), None));
                }
            } else {
                positional.push(a.clone());
            }
        }
        Ok(Self { positional, flags })
    }

    fn get(&self, name: &str) -> Option<&str> {
        self.flags.iter().find(|(n, _)| n == name).and_then(|(_, v)| v.as_deref())
    }

    fn has(&self, name: &str) -> bool {
        self.flags.iter().any(|(n, _)| n == name)
    }

    fn dir(&self) -> Result<PathBuf> {
        self.positional.get(1).map(PathBuf::from).ok_or_else(|| Error::Input(format!("missing DIR\n{USAGE}")))
    }
}

/// Runs one command, writing its output to `out`; returns the process exit code.
pub fn run(argv: &[String], out: &mut dyn Write) -> Result<i32> {
    let args = Args::parse(argv, &["out", "tag", "binary-dims", "index", "out-dir", "horizon"])?;
    let io = |e: std::io::Error| Error::io("<stdout>", e);
    match args.positional.first().map(|s| s.as_str()) {
        Some("info") => {
            let ds = LeRobotDataset::open(args.dir()?)?;
            writeln!(out, "{}", serde_json::to_string_pretty(&info_json(&ds)).unwrap()).map_err(io)?;
            Ok(0)
        }
        Some("stats") => {
            let dims: Vec<usize> = match args.get("binary-dims") {
                None => vec![],
                Some(s) => {
                    s.split(',').map(|d| d.trim().parse().map_err(|_| Error::Input(format!("--binary-dims: `{d}` is not an index")))).collect::<Result<_>>()?
                }
            };
            let dirs = &args.positional[1..];
            if dirs.is_empty() {
                return Err(Error::Input(format!("missing DIR\n{USAGE}")));
            }
            // Tag per dataset: --tag for all, else its info.json robot_type.
            let mut parts = Vec::new();
            for dir in dirs {
                let ds = LeRobotDataset::open(dir)?;
                let tag = args.get("tag").map(str::to_string).or_else(|| ds.meta.info.robot_type.clone()).unwrap_or_else(|| "default".into());
                parts.push((tag, dataset_stats(&ds, &dims)?));
            }
            let all = merge_by_tag(&parts)?;
            match args.get("out") {
                Some(file) => all.save(Path::new(file))?,
                None => writeln!(out, "{}", all.to_json_string()).map_err(io)?,
            }
            Ok(0)
        }
        Some("verify") => {
            let ds = LeRobotDataset::open(args.dir()?)?;
            let rep = verify(&ds);
            for p in &rep.problems {
                writeln!(out, "{p}").map_err(io)?;
            }
            writeln!(out, "{} episodes, {} frames, {} video frames decoded, {} problems", rep.episodes, rep.frames, rep.decoded_frames, rep.problems.len())
                .map_err(io)?;
            Ok(if rep.problems.is_empty() { 0 } else { 1 })
        }
        Some("sample") => {
            let ds = LeRobotDataset::open(args.dir()?)?;
            let index: usize = args
                .get("index")
                .ok_or_else(|| Error::Input(format!("sample needs --index N\n{USAGE}")))?
                .parse()
                .map_err(|_| Error::Input("--index must be a frame number".into()))?;
            let dir = PathBuf::from(args.get("out-dir").ok_or_else(|| Error::Input(format!("sample needs --out-dir D\n{USAGE}")))?);
            let horizon = args.get("horizon").map_or(Ok(16), |h| h.parse().map_err(|_| Error::Input("--horizon must be a number".into())))?;
            let opts = SampleOptions {
                action_horizon: horizon,
                delta_actions: args.has("delta-actions"),
                include_state: !ds.keys.state.is_empty(),
                image_size: None,
                robot_tag: ds.meta.info.robot_type.clone().unwrap_or_default(),
                ..Default::default()
            };
            let ex = sample(&ds, index, &opts)?;
            std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
            let mut images = Vec::new();
            for (cam, img) in ds.keys.cameras.iter().zip(&ex.images) {
                let name = format!("{cam}.png");
                write_png(&dir.join(&name), img)?;
                images.push(json!({"camera": cam, "file": name, "width": img.width(), "height": img.height()}));
            }
            let rows = |m: &starvla_core::Matrix| -> Vec<Vec<f32>> { (0..m.rows()).map(|r| m.row(r).to_vec()).collect() };
            let fi = ds.frame_info(index)?;
            let j = json!({
                "index": index, "episode_index": fi.episode_index, "frame_index": fi.frame_index,
                "timestamp": fi.timestamp, "instruction": ex.instruction, "robot_tag": ex.robot_tag,
                "state": ex.state.as_ref().map(rows), "action": ex.action.as_ref().map(rows), "images": images,
            });
            let path = dir.join("sample.json");
            std::fs::write(&path, serde_json::to_string_pretty(&j).unwrap()).map_err(|e| Error::io(&path, e))?;
            writeln!(out, "{}", path.display()).map_err(io)?;
            Ok(0)
        }
        _ => {
            writeln!(out, "{USAGE}").map_err(io)?;
            Ok(2)
        }
    }
}

/// `info` as JSON.
pub fn info_json(ds: &LeRobotDataset) -> Value {
    let i = &ds.meta.info;
    let features: serde_json::Map<String, Value> =
        i.features.iter().map(|(k, f)| (k.clone(), json!({"dtype": f.dtype, "shape": f.shape, "names": f.names}))).collect();
    json!({
        "path": ds.root().display().to_string(),
        "version": i.codebase_version,
        "layout": match ds.meta.version { Version::V2 => "v2", Version::V3 => "v3" },
        "robot_type": i.robot_type,
        "fps": i.fps,
        "episodes": ds.episodes().len(),
        "frames": ds.len(),
        "tasks": ds.meta.tasks.len(),
        "cameras": ds.keys.cameras,
        "state_dim": ds.keys.state_dim(),
        "action_dim": ds.keys.action_dim(),
        "modality_json": ds.keys.from_modality_json,
        "features": features,
    })
}

/// Writes an RGB8 PNG.
pub fn write_png(path: &Path, img: &RgbImage) -> Result<()> {
    let file = std::fs::File::create(path).map_err(|e| Error::io(path, e))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), img.width() as u32, img.height() as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let perr = |e: png::EncodingError| Error::Parse { file: path.display().to_string(), message: e.to_string() };
    let mut w = enc.write_header().map_err(perr)?;
    w.write_image_data(img.as_bytes()).map_err(perr)?;
    Ok(())
}
