//! A LeRobot dataset directory (v2.0, v2.1 or v3.0) read as frames and samples.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use starvla_core::{Error, Matrix, Result};

use super::meta::{DatasetMeta, Episode, Info, Version};
use super::modality::{KeySpec, Slice};
use super::table::Table;
use crate::cache::Lru;
use crate::video::{DEFAULT_TOLERANCE_S, DecoderPool};

/// Adds "episode N" to an error (and turns an I/O error into one naming the file).
pub fn in_episode(e: Error, episode: i64) -> Error {
    match e {
        Error::Parse { file, message } if !message.starts_with("episode ") => Error::Parse { file, message: format!("episode {episode}: {message}") },
        Error::Io { path, source } => Error::Parse { file: path.display().to_string(), message: format!("episode {episode}: {source}") },
        other => other,
    }
}

/// The columns of one data parquet that samples need.
#[derive(Debug)]
pub struct FrameTable {
    pub path: PathBuf,
    pub num_rows: usize,
    pub index: Vec<i64>,
    pub episode_index: Vec<i64>,
    pub frame_index: Vec<i64>,
    pub timestamp: Vec<f64>,
    /// The instruction's index into the tasks table (`task_index`, or modality.json's
    /// annotation column).
    pub task_index: Option<Vec<i64>>,
    /// Numeric feature -> (dim, row-major values).
    pub features: HashMap<String, (usize, Vec<f64>)>,
}

impl FrameTable {
    /// Reads `path`, checking every numeric feature's width against `info.json`.
    pub fn read(path: &Path, info: &Info, wanted: &[String], instruction_key: &str) -> Result<Self> {
        let mut names: Vec<&str> = vec!["index", "episode_index", "frame_index", "timestamp", instruction_key];
        names.extend(wanted.iter().map(|s| s.as_str()));
        let t = Table::read(path, Some(&names))?;
        let task_index = t.columns.contains_key(instruction_key).then(|| t.ints(instruction_key, path)).transpose()?;
        let mut features = HashMap::new();
        for key in wanted {
            let (dim, values) = t.num(key, path)?;
            let want = info.feature(key, path.parent().unwrap_or(path))?.numel();
            if dim != want {
                return Err(Error::Parse {
                    file: path.display().to_string(),
                    message: format!("feature `{key}` has {dim} values per frame, meta/info.json says shape {:?}", info.features[key].shape),
                });
            }
            features.insert(key.clone(), (dim, values.to_vec()));
        }
        Ok(Self {
            path: path.to_path_buf(),
            num_rows: t.num_rows,
            index: t.ints("index", path)?,
            episode_index: t.ints("episode_index", path)?,
            frame_index: t.ints("frame_index", path)?,
            timestamp: t.num("timestamp", path)?.1.to_vec(),
            task_index,
            features,
        })
    }

    /// The row holding global frame `index`.
    pub fn row_of(&self, index: usize) -> Result<usize> {
        let first = *self.index.first().ok_or_else(|| Error::Parse { file: self.path.display().to_string(), message: "has no rows".into() })?;
        let r = index as i64 - first;
        if r >= 0 && (r as usize) < self.num_rows && self.index[r as usize] == index as i64 {
            return Ok(r as usize);
        }
        self.index
            .iter()
            .position(|&i| i == index as i64)
            .ok_or_else(|| Error::Parse { file: self.path.display().to_string(), message: format!("has no row with index {index}") })
    }

    /// Concatenated slices of row `r`.
    pub fn gather(&self, slices: &[Slice], r: usize, out: &mut Vec<f32>) {
        for s in slices {
            let (dim, v) = &self.features[&s.key];
            out.extend(v[r * dim + s.start..r * dim + s.end].iter().map(|&x| x as f32));
        }
    }
}

/// One frame's bookkeeping columns.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameInfo {
    pub index: usize,
    pub episode_index: i64,
    pub frame_index: i64,
    pub timestamp: f64,
    pub task: String,
}

/// The encoded frames of one image feature in one data file: `((file, key), frames)`.
type ImageColumn = ((PathBuf, String), Arc<Vec<Vec<u8>>>);

/// An open LeRobot dataset. Cheap to share between threads (`&self` everywhere).
#[derive(Debug)]
pub struct LeRobotDataset {
    pub meta: DatasetMeta,
    pub keys: KeySpec,
    pub tolerance_s: f64,
    tables: Mutex<Lru<PathBuf, Arc<FrameTable>>>,
    /// Encoded frames of image features, per (data file, key); a few kept.
    image_columns: Mutex<Vec<ImageColumn>>,
    videos: DecoderPool,
}

/// Decoded data parquet files stay in memory up to about this many bytes per dataset (least
/// recently used first out).
const TABLE_CACHE_BYTES: usize = 512 << 20;

impl LeRobotDataset {
    /// Opens `root` (the directory holding `meta/`), detecting the version from `info.json`.
    pub fn open(root: impl AsRef<Path>) -> Result<Self> {
        let root = root.as_ref();
        let info = Info::load(root)?;
        let keys = KeySpec::load(root, &info)?;
        let meta = match info.version(root)? {
            Version::V2 => super::v2::load(root, info)?,
            Version::V3 => super::v3::load(root, info)?,
        };
        Ok(Self {
            meta,
            keys,
            tolerance_s: DEFAULT_TOLERANCE_S,
            tables: Mutex::new(Lru::new(TABLE_CACHE_BYTES)),
            image_columns: Mutex::new(Vec::new()),
            videos: DecoderPool::default(),
        })
    }

    pub fn root(&self) -> &Path {
        &self.meta.root
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.meta.num_frames()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn fps(&self) -> f64 {
        self.meta.info.fps
    }

    pub fn episodes(&self) -> &[Episode] {
        &self.meta.episodes
    }

    fn numeric_keys(&self) -> Vec<String> {
        let mut v: Vec<String> = self.keys.state.iter().chain(&self.keys.action).map(|s| s.key.clone()).collect();
        v.sort();
        v.dedup();
        v
    }

    /// The data table of `episode` (cached).
    pub fn table(&self, episode: &Episode) -> Result<Arc<FrameTable>> {
        if let Some(t) = self.tables.lock().unwrap().get(&episode.data_path) {
            return Ok(t.clone());
        }
        if !episode.data_path.exists() {
            return Err(Error::Parse {
                file: episode.data_path.display().to_string(),
                message: format!("episode {}: data file is missing (listed in the metadata)", episode.episode_index),
            });
        }
        let t = Arc::new(
            FrameTable::read(&episode.data_path, &self.meta.info, &self.numeric_keys(), &self.keys.instruction_key)
                .map_err(|e| in_episode(e, episode.episode_index))?,
        );
        let bytes = t.num_rows * 8 * (5 + t.features.values().map(|(d, _)| d).sum::<usize>());
        self.tables.lock().unwrap().insert(episode.data_path.clone(), t.clone(), bytes);
        Ok(t)
    }

    /// Episode, table and row of global frame `index`, with the row checked against the episode.
    pub fn locate(&self, index: usize) -> Result<(&Episode, Arc<FrameTable>, usize)> {
        let ep = self.meta.episode_of(index)?;
        let table = self.table(ep)?;
        let err = |m: String| Error::Parse { file: table.path.display().to_string(), message: format!("episode {}: {m}", ep.episode_index) };
        let r = table.row_of(index).map_err(|e| in_episode(e, ep.episode_index))?;
        if table.episode_index[r] != ep.episode_index {
            return Err(err(format!("row of frame {index} has episode_index {}", table.episode_index[r])));
        }
        // The whole episode must be in this file.
        let last = r + (ep.to_index - 1 - index);
        if last >= table.num_rows || table.index[last] != (ep.to_index - 1) as i64 {
            return Err(err(format!("the file does not hold all {} frames of the episode (index {}..{})", ep.length, ep.from_index, ep.to_index)));
        }
        Ok((ep, table, r))
    }

    /// Bookkeeping of frame `index`: episode, frame index, timestamp, task.
    pub fn frame_info(&self, index: usize) -> Result<FrameInfo> {
        let (ep, t, r) = self.locate(index)?;
        let task = match &t.task_index {
            Some(ti) => self.meta.task(ti[r], ep.episode_index)?.to_string(),
            None => ep.tasks.first().cloned().unwrap_or_default(),
        };
        Ok(FrameInfo { index, episode_index: ep.episode_index, frame_index: t.frame_index[r], timestamp: t.timestamp[r], task })
    }

    /// The state `[1, D]` at frame `index` (None when the dataset has no state).
    pub fn state(&self, index: usize) -> Result<Option<Matrix>> {
        if self.keys.state.is_empty() {
            return Ok(None);
        }
        let (_, t, r) = self.locate(index)?;
        let mut v = Vec::with_capacity(self.keys.state_dim());
        t.gather(&self.keys.state, r, &mut v);
        Ok(Some(Matrix::new(1, v.len(), v)?))
    }

    /// The action chunk `[T, D]` of delta indices `0..horizon` from frame `index`; past the
    /// episode end rows repeat the last action (`absolute`) or are zero (delta actions). A
    /// modality.json slice with its own `absolute` flag overrides `absolute` for its columns.
    pub fn action_chunk(&self, index: usize, horizon: usize, absolute: bool) -> Result<Matrix> {
        let (ep, t, r) = self.locate(index)?;
        let d = self.keys.action_dim();
        let mut v = Vec::with_capacity(horizon * d);
        let last_row = r + (ep.to_index - 1 - index);
        for k in 0..horizon {
            let row = r + k;
            for s in &self.keys.action {
                let (dim, vals) = &t.features[&s.key];
                let src = if row <= last_row {
                    Some(row)
                } else if s.absolute.unwrap_or(absolute) {
                    Some(last_row)
                } else {
                    None
                };
                match src {
                    Some(q) => v.extend(vals[q * dim + s.start..q * dim + s.end].iter().map(|&x| x as f32)),
                    None => v.extend(std::iter::repeat_n(0.0, s.end - s.start)),
                }
            }
        }
        Matrix::new(horizon, d, v)
    }

    /// StarVLA's `delete_pause_frame` rule: the global indices of frames where the robot moves,
    /// i.e. some translation action exceeds `eps` in magnitude (StarVLA: 5e-4) or the gripper
    /// action differs from the previous frame's. Translation is the modality.json slice
    /// `delta_eef_position`, else slices `x`, `y`, `z`, else the whole action; the gripper is the
    /// slice `gripper_close` or `gripper` (first column), else none.
    pub fn moving_frames(&self, eps: f64) -> Result<Vec<usize>> {
        let a = &self.keys.action;
        let named = |n: &str| a.iter().find(|s| s.name == n);
        let translation: Vec<&Slice> = match named("delta_eef_position") {
            Some(s) => vec![s],
            None => match (named("x"), named("y"), named("z")) {
                (Some(x), Some(y), Some(z)) => vec![x, y, z],
                _ => a.iter().collect(),
            },
        };
        let gripper = named("gripper_close").or_else(|| named("gripper"));
        let mut out = Vec::new();
        for ep in self.episodes() {
            let t = self.table(ep)?;
            let r0 = t.row_of(ep.from_index).map_err(|e| in_episode(e, ep.episode_index))?;
            let grip = |r: usize| {
                gripper.map(|s| {
                    let (d, v) = &t.features[&s.key];
                    v[r * d + s.start]
                })
            };
            for k in 0..ep.length {
                let r = r0 + k;
                let moves = translation.iter().any(|s| {
                    let (d, v) = &t.features[&s.key];
                    v[r * d + s.start..r * d + s.end].iter().any(|x| x.abs() > eps)
                });
                let prev = if k == 0 { r } else { r - 1 };
                if moves || grip(r) != grip(prev) {
                    out.push(ep.from_index + k);
                }
            }
        }
        Ok(out)
    }

    /// The frame of image feature `cam` stored in the data parquet (PNG; what LeRobot writes).
    pub fn parquet_image(&self, ep: &Episode, t: &FrameTable, r: usize, cam: &str) -> Result<starvla_core::RgbImage> {
        let key = (t.path.clone(), cam.to_string());
        let cached = self.image_columns.lock().unwrap().iter().find(|(k, _)| *k == key).map(|(_, v)| v.clone());
        let col = match cached {
            Some(c) => c,
            None => {
                let table = Table::read(&t.path, Some(&[cam])).map_err(|e| in_episode(e, ep.episode_index))?;
                let c = match table.columns.get(cam) {
                    Some(super::table::Column::Bytes(b)) => Arc::new(b.clone()),
                    _ => {
                        return Err(Error::Parse {
                            file: t.path.display().to_string(),
                            message: format!("episode {}: image feature `{cam}` is not a column of encoded images", ep.episode_index),
                        });
                    }
                };
                let mut cache = self.image_columns.lock().unwrap();
                if cache.len() >= 4 {
                    cache.remove(0);
                }
                cache.push((key, c.clone()));
                c
            }
        };
        let bytes = col.get(r).ok_or_else(|| Error::Parse {
            file: t.path.display().to_string(),
            message: format!("episode {}: image column `{cam}` has no row {r}", ep.episode_index),
        })?;
        crate::image::decode(bytes).map_err(|m| Error::Parse {
            file: t.path.display().to_string(),
            message: format!("episode {}: frame {} of `{cam}`: {m}", ep.episode_index, t.frame_index[r]),
        })
    }

    /// One image per camera of [`KeySpec::cameras`] at frame `index`, at the stored size.
    pub fn images(&self, index: usize) -> Result<Vec<starvla_core::RgbImage>> {
        let (ep, t, r) = self.locate(index)?;
        let ts = t.timestamp[r];
        self.keys
            .cameras
            .iter()
            .map(|cam| {
                if self.meta.info.features[cam].is_image() {
                    return self.parquet_image(ep, &t, r, cam);
                }
                let v = ep.videos.get(cam).ok_or_else(|| Error::Parse {
                    file: self.root().join("meta").display().to_string(),
                    message: format!("episode {}: no video location for camera `{cam}`", ep.episode_index),
                })?;
                let img =
                    self.videos.frames_at(&v.path, &[v.from_timestamp + ts], self.tolerance_s).map_err(|e| in_episode(e, ep.episode_index))?.pop().unwrap();
                if let Some(hw) = self.meta.info.features[cam].image_hw()
                    && hw != (img.height(), img.width())
                {
                    return Err(Error::Parse {
                        file: v.path.display().to_string(),
                        message: format!(
                            "episode {}: frames are {}x{} (HxW), meta/info.json says {:?}",
                            ep.episode_index,
                            img.height(),
                            img.width(),
                            self.meta.info.features[cam].shape
                        ),
                    });
                }
                Ok(img)
            })
            .collect()
    }
}
