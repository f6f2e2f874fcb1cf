//! Records episodes as a LeRobot v3.0 dataset (what lerobot 0.6.1's `LeRobotDataset` reads):
//! `data/chunk-000/file-000.parquet` (snappy; vectors as `FixedSizeList<Float32>`), one mp4 per
//! camera with the episodes concatenated (AV1 through libsvtav1, or H.264 through libx264;
//! yuv420p, GOP 2) or, with [`VideoCodec::Png`], each frame a PNG in the data parquet (LeRobot's
//! `image` features, what `use_videos=False` records; needs no FFmpeg), `meta/info.json`, `meta/tasks.parquet`, `meta/episodes/chunk-000/file-000.parquet`
//! and `meta/stats.json` (min/max/mean/std/count/q01..q99 of the numeric features, and of the
//! cameras per channel in [0, 1] from exact histograms of every frame, shape `[3, 1, 1]`).
//!
//! Everything goes into one data file and one video file per camera (LeRobot splits at 100 MB /
//! 200 MB; a recording larger than that is still one file here, which LeRobot reads as well).

use std::collections::HashMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::{ArrayRef, BinaryArray, FixedSizeListArray, Float32Array, Float64Array, Int64Array, ListArray, RecordBatch, StringArray, StructArray};
use arrow_buffer::OffsetBuffer;
use arrow_schema::{DataType, Field, Fields, Schema};
use parquet::arrow::ArrowWriter;
use parquet::basic::Compression;
use parquet::file::properties::WriterProperties;
use serde_json::{Value, json};
use starvla_core::{Error, Result, RgbImage};

use crate::stats::RunningStats;

pub use super::codec::VideoCodec;

/// The PNG cameras' frames, per feature key, for the data parquet.
type PngColumns = Vec<(String, Vec<Vec<u8>>)>;

/// The schema of a recording.
#[derive(Debug, Clone, PartialEq)]
pub struct WriterConfig {
    pub fps: u32,
    pub robot_type: Option<String>,
    /// `(feature key, height, width)`, e.g. `("observation.images.front", 224, 224)`.
    pub cameras: Vec<(String, usize, usize)>,
    /// Width of `observation.state` (None: no state).
    pub state_dim: Option<usize>,
    pub action_dim: usize,
    pub codec: VideoCodec,
    /// Encoder quality (LeRobot: 30 for AV1; unused for PNG).
    pub crf: u32,
}

fn werr(path: &Path, message: impl Into<String>) -> Error {
    Error::Parse { file: path.display().to_string(), message: message.into() }
}

/// Where one camera's frames go.
enum Sink {
    #[cfg(feature = "video")]
    Mp4(super::mp4_encoder::Mp4Encoder),
    /// PNG bytes of every frame so far, held in memory until `finalize` writes the data parquet
    /// (some 10 KB a frame at 112x112: fine for demonstrations, not for hours of large frames).
    Png(Vec<Vec<u8>>),
}

/// One camera of the recording.
struct Camera {
    /// The mp4, or for PNG cameras the data parquet (for error messages).
    path: PathBuf,
    width: usize,
    height: usize,
    frames: usize,
    /// Per channel, how many pixels had each value (for `stats.json`).
    histogram: [[u64; 256]; 3],
    sink: Sink,
}

impl Camera {
    fn open(root: &Path, key: &str, width: usize, height: usize, cfg: &WriterConfig) -> Result<Self> {
        let (path, sink) = match cfg.codec {
            VideoCodec::Png => (root.join("data/chunk-000/file-000.parquet"), Sink::Png(Vec::new())),
            #[cfg(feature = "video")]
            codec => {
                let path = root.join(format!("videos/{key}/chunk-000/file-000.mp4"));
                let enc = super::mp4_encoder::Mp4Encoder::open(&path, width, height, cfg.fps, codec, cfg.crf)?;
                (path, Sink::Mp4(enc))
            }
            #[cfg(not(feature = "video"))]
            codec => {
                return Err(werr(
                    &root.join(format!("videos/{key}")),
                    format!(
                        "{codec:?} video needs FFmpeg, and this build has none (starvla-data without its `video` \
                         feature): record cameras as PNG images instead (`--codec png`)"
                    ),
                ));
            }
        };
        Ok(Self { path, width, height, frames: 0, histogram: [[0; 256]; 3], sink })
    }

    fn push(&mut self, img: &RgbImage) -> Result<()> {
        if (img.width(), img.height()) != (self.width, self.height) {
            return Err(werr(&self.path, format!("frame is {}x{} (WxH), the camera was declared {}x{}", img.width(), img.height(), self.width, self.height)));
        }
        for p in img.as_bytes().chunks_exact(3) {
            for (hist, &v) in self.histogram.iter_mut().zip(p) {
                hist[v as usize] += 1;
            }
        }
        self.frames += 1;
        match &mut self.sink {
            #[cfg(feature = "video")]
            Sink::Mp4(enc) => enc.push(img),
            Sink::Png(frames) => {
                frames.push(encode_png(img).map_err(|m| werr(&self.path, m))?);
                Ok(())
            }
        }
    }
}

/// Lossless RGB8 PNG.
fn encode_png(img: &RgbImage) -> std::result::Result<Vec<u8>, String> {
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, img.width() as u32, img.height() as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc.write_header().map_err(|e| format!("cannot encode PNG: {e}"))?;
    w.write_image_data(img.as_bytes()).map_err(|e| format!("cannot encode PNG: {e}"))?;
    w.finish().map_err(|e| format!("cannot encode PNG: {e}"))?;
    Ok(out)
}

/// LeRobot's image statistics (values in [0, 1], shape `[3, 1, 1]`) from exact histograms.
fn image_stats(h: &[[u64; 256]; 3], frames: u64) -> Value {
    let nest = |v: [f64; 3]| json!([[[v[0]]], [[v[1]]], [[v[2]]]]);
    let per = |f: &dyn Fn(&[u64; 256]) -> f64| nest([f(&h[0]), f(&h[1]), f(&h[2])]);
    let count: u64 = h[0].iter().sum();
    let order = |c: &[u64; 256], k: u64| -> f64 {
        let mut seen = 0;
        for (v, n) in c.iter().enumerate() {
            seen += n;
            if k < seen {
                return v as f64 / 255.0;
            }
        }
        1.0
    };
    let quant = |c: &[u64; 256], q: f64| -> f64 {
        let hpos = (count.max(1) - 1) as f64 * q;
        let (lo, hi) = (hpos.floor() as u64, hpos.ceil() as u64);
        let a = order(c, lo);
        a + (hpos - lo as f64) * (order(c, hi) - a)
    };
    let mean = |c: &[u64; 256]| c.iter().enumerate().map(|(v, n)| v as f64 / 255.0 * *n as f64).sum::<f64>() / count.max(1) as f64;
    let std = |c: &[u64; 256]| {
        let m = mean(c);
        (c.iter().enumerate().map(|(v, n)| (v as f64 / 255.0 - m).powi(2) * *n as f64).sum::<f64>() / count.max(1) as f64).sqrt()
    };
    let mut m = serde_json::Map::new();
    m.insert("min".into(), per(&|c| c.iter().position(|&n| n > 0).unwrap_or(0) as f64 / 255.0));
    m.insert("max".into(), per(&|c| c.iter().rposition(|&n| n > 0).unwrap_or(0) as f64 / 255.0));
    m.insert("mean".into(), per(&mean));
    m.insert("std".into(), per(&std));
    m.insert("count".into(), json!([frames]));
    for (name, q) in [("q01", 0.01), ("q10", 0.10), ("q50", 0.50), ("q90", 0.90), ("q99", 0.99)] {
        m.insert(name.into(), per(&|c| quant(c, q)));
    }
    Value::Object(m)
}

#[derive(Debug, Clone)]
struct EpisodeRecord {
    index: i64,
    length: usize,
    tasks: Vec<String>,
    from: usize,
}

/// A recording in progress. `add_frame` ... `save_episode`, repeated, then `finalize`.
pub struct LeRobotWriter {
    root: PathBuf,
    cfg: WriterConfig,
    cameras: Vec<Camera>,
    tasks: Vec<String>,
    task_of: HashMap<String, i64>,
    episodes: Vec<EpisodeRecord>,
    // All frames so far (numbers only).
    state: Vec<f32>,
    action: Vec<f32>,
    timestamp: Vec<f32>,
    frame_index: Vec<i64>,
    episode_index: Vec<i64>,
    task_index: Vec<i64>,
    /// Frames of the episode being recorded.
    current: usize,
    current_tasks: Vec<String>,
}

impl LeRobotWriter {
    /// Starts a dataset at `root` (which must not hold one already).
    pub fn create(root: impl AsRef<Path>, cfg: WriterConfig) -> Result<Self> {
        let root = root.as_ref().to_path_buf();
        if root.join("meta/info.json").exists() {
            return Err(werr(&root.join("meta/info.json"), "a dataset exists here already"));
        }
        if cfg.fps == 0 || cfg.action_dim == 0 {
            return Err(Error::Input("writer: fps and action_dim must be positive".into()));
        }
        let cameras = cfg.cameras.iter().map(|(key, h, w)| Camera::open(&root, key, *w, *h, &cfg)).collect::<Result<_>>()?;
        Ok(Self {
            root,
            cfg,
            cameras,
            tasks: Vec::new(),
            task_of: HashMap::new(),
            episodes: Vec::new(),
            state: Vec::new(),
            action: Vec::new(),
            timestamp: Vec::new(),
            frame_index: Vec::new(),
            episode_index: Vec::new(),
            task_index: Vec::new(),
            current: 0,
            current_tasks: Vec::new(),
        })
    }

    /// Appends one frame of the current episode: one image per camera (declared order), state,
    /// action and the task string.
    pub fn add_frame(&mut self, images: &[RgbImage], state: Option<&[f32]>, action: &[f32], task: &str) -> Result<()> {
        let ep = self.episodes.len();
        let fail = |m: String| Error::Input(format!("writer: episode {ep}, frame {}: {m}", self.current));
        if images.len() != self.cameras.len() {
            return Err(fail(format!("{} images for {} cameras", images.len(), self.cameras.len())));
        }
        if action.len() != self.cfg.action_dim {
            return Err(fail(format!("action has {} values, declared {}", action.len(), self.cfg.action_dim)));
        }
        match (state, self.cfg.state_dim) {
            (Some(s), Some(d)) if s.len() == d => self.state.extend_from_slice(s),
            (None, None) => {}
            (s, d) => return Err(fail(format!("state of {:?} values, declared {:?}", s.map(|s| s.len()), d))),
        }
        for (cam, img) in self.cameras.iter_mut().zip(images) {
            cam.push(img)?;
        }
        let t = match self.task_of.get(task) {
            Some(&t) => t,
            None => {
                let t = self.tasks.len() as i64;
                self.tasks.push(task.to_string());
                self.task_of.insert(task.to_string(), t);
                t
            }
        };
        if !self.current_tasks.iter().any(|x| x == task) {
            self.current_tasks.push(task.to_string());
        }
        self.action.extend_from_slice(action);
        self.timestamp.push((self.current as f64 / self.cfg.fps as f64) as f32);
        self.frame_index.push(self.current as i64);
        self.episode_index.push(ep as i64);
        self.task_index.push(t);
        self.current += 1;
        Ok(())
    }

    /// Closes the current episode.
    pub fn save_episode(&mut self) -> Result<()> {
        if self.current == 0 {
            return Err(Error::Input(format!("writer: episode {} has no frames", self.episodes.len())));
        }
        let from = self.frame_index.len() - self.current;
        self.episodes.push(EpisodeRecord { index: self.episodes.len() as i64, length: self.current, tasks: std::mem::take(&mut self.current_tasks), from });
        self.current = 0;
        Ok(())
    }

    fn props() -> WriterProperties {
        WriterProperties::builder().set_compression(Compression::SNAPPY).build()
    }

    fn write_parquet(path: &Path, batch: RecordBatch) -> Result<()> {
        if let Some(d) = path.parent() {
            std::fs::create_dir_all(d).map_err(|e| Error::io(d, e))?;
        }
        let file = File::create(path).map_err(|e| Error::io(path, e))?;
        let mut w = ArrowWriter::try_new(file, batch.schema(), Some(Self::props())).map_err(|e| werr(path, e.to_string()))?;
        w.write(&batch).map_err(|e| werr(path, e.to_string()))?;
        w.close().map_err(|e| werr(path, e.to_string()))?;
        Ok(())
    }

    fn vector(values: &[f32], dim: usize) -> (Field, ArrayRef) {
        let child = Arc::new(Field::new("element", DataType::Float32, true));
        let arr = FixedSizeListArray::new(child.clone(), dim as i32, Arc::new(Float32Array::from(values.to_vec())), None);
        (Field::new("x", DataType::FixedSizeList(child, dim as i32), true), Arc::new(arr))
    }

    /// Writes the data, the metadata and closes the videos. An open episode is an error.
    pub fn finalize(mut self) -> Result<()> {
        if self.current > 0 {
            return Err(Error::Input(format!("writer: episode {} has {} frames but was not saved (call save_episode)", self.episodes.len(), self.current)));
        }
        let (image_stats, png_columns) = self.close_cameras()?;
        self.write_data(png_columns)?;
        self.write_tasks()?;
        self.write_episodes()?;
        self.write_stats(image_stats)?;
        self.write_info()
    }

    /// Finishes the mp4s; returns each camera's image statistics and the PNG cameras' frames.
    fn close_cameras(&mut self) -> Result<(Vec<Value>, PngColumns)> {
        let mut image_stats_of = Vec::new();
        let mut png_columns = Vec::new();
        for ((key, _, _), cam) in self.cfg.cameras.iter().zip(std::mem::take(&mut self.cameras)) {
            image_stats_of.push(image_stats(&cam.histogram, cam.frames as u64));
            match cam.sink {
                #[cfg(feature = "video")]
                Sink::Mp4(enc) => enc.finish()?,
                Sink::Png(frames) => png_columns.push((key.clone(), frames)),
            }
        }
        Ok((image_stats_of, png_columns))
    }

    /// `index` of every frame (the dataset-wide frame number).
    fn global_index(&self) -> Vec<i64> {
        (0..self.frame_index.len() as i64).collect()
    }

    /// Feature keys of the cameras stored as mp4 (none for PNG recordings).
    fn video_cameras(&self) -> Vec<&String> {
        if self.cfg.codec == VideoCodec::Png { Vec::new() } else { self.cfg.cameras.iter().map(|(k, _, _)| k).collect() }
    }

    /// `data/chunk-000/file-000.parquet`: state, action, PNG cameras, timestamps and indices,
    /// with the HF `datasets` feature metadata.
    fn write_data(&self, png_columns: PngColumns) -> Result<()> {
        let mut fields = Vec::new();
        let mut cols: Vec<ArrayRef> = Vec::new();
        let mut hf = serde_json::Map::new();
        if let Some(d) = self.cfg.state_dim {
            let (f, a) = Self::vector(&self.state, d);
            fields.push(f.with_name("observation.state"));
            cols.push(a);
            hf.insert("observation.state".into(), json!({"feature": {"dtype": "float32", "_type": "Value"}, "length": d, "_type": "List"}));
        }
        let (f, a) = Self::vector(&self.action, self.cfg.action_dim);
        fields.push(f.with_name("action"));
        cols.push(a);
        hf.insert("action".into(), json!({"feature": {"dtype": "float32", "_type": "Value"}, "length": self.cfg.action_dim, "_type": "List"}));
        // PNG cameras: HF `Image` columns, struct {bytes, path} as `datasets` writes them.
        for (key, frames) in png_columns {
            let struct_fields = Fields::from(vec![Field::new("bytes", DataType::Binary, true), Field::new("path", DataType::Utf8, true)]);
            let bytes: ArrayRef = Arc::new(BinaryArray::from_iter_values(frames.iter().map(|b| b.as_slice())));
            let paths: ArrayRef = Arc::new(StringArray::from(vec![None::<&str>; frames.len()]));
            let arr = StructArray::new(struct_fields.clone(), vec![bytes, paths], None);
            fields.push(Field::new(key.clone(), DataType::Struct(struct_fields), true));
            cols.push(Arc::new(arr));
            hf.insert(key, json!({"_type": "Image"}));
        }
        fields.push(Field::new("timestamp", DataType::Float32, true));
        cols.push(Arc::new(Float32Array::from(self.timestamp.clone())));
        hf.insert("timestamp".into(), json!({"dtype": "float32", "_type": "Value"}));
        let index = self.global_index();
        for (name, v) in [("frame_index", &self.frame_index), ("episode_index", &self.episode_index), ("index", &index), ("task_index", &self.task_index)] {
            fields.push(Field::new(name, DataType::Int64, true));
            cols.push(Arc::new(Int64Array::from(v.clone())));
            hf.insert(name.into(), json!({"dtype": "int64", "_type": "Value"}));
        }
        let meta: HashMap<String, String> = [("huggingface".to_string(), json!({"info": {"features": hf}}).to_string())].into_iter().collect();
        let schema = Arc::new(Schema::new(fields).with_metadata(meta));
        let data_path = self.root.join("data/chunk-000/file-000.parquet");
        Self::write_parquet(&data_path, RecordBatch::try_new(schema, cols).map_err(|e| werr(&data_path, e.to_string()))?)?;

        Ok(())
    }

    /// `meta/tasks.parquet` (pandas index `task`).
    fn write_tasks(&self) -> Result<()> {
        let tasks_path = self.root.join("meta/tasks.parquet");
        let pandas = json!({
            "index_columns": ["task"],
            "column_indexes": [{"name": null, "field_name": null, "pandas_type": "unicode", "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
            "columns": [
                {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": null},
                {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object", "metadata": null}],
            "attributes": {}, "creator": {"library": "starvla-data", "version": env!("CARGO_PKG_VERSION")}, "pandas_version": "2.3.3"
        });
        let schema = Arc::new(
            Schema::new(vec![Field::new("task_index", DataType::Int64, true), Field::new("task", DataType::Utf8, true)])
                .with_metadata([("pandas".to_string(), pandas.to_string())].into_iter().collect::<HashMap<String, String>>()),
        );
        let batch = RecordBatch::try_new(
            schema,
            vec![Arc::new(Int64Array::from((0..self.tasks.len() as i64).collect::<Vec<_>>())), Arc::new(StringArray::from(self.tasks.clone()))],
        )
        .map_err(|e| werr(&tasks_path, e.to_string()))?;
        Self::write_parquet(&tasks_path, batch)
    }

    /// `meta/episodes/chunk-000/file-000.parquet`: per episode its range, tasks and video spans.
    fn write_episodes(&self) -> Result<()> {
        let fps = self.cfg.fps as f64;
        let ep_path = self.root.join("meta/episodes/chunk-000/file-000.parquet");
        let eps = &self.episodes;
        let ints = |f: &dyn Fn(&EpisodeRecord) -> i64| -> ArrayRef { Arc::new(Int64Array::from(eps.iter().map(f).collect::<Vec<_>>())) };
        let floats = |f: &dyn Fn(&EpisodeRecord) -> f64| -> ArrayRef { Arc::new(Float64Array::from(eps.iter().map(f).collect::<Vec<_>>())) };
        let task_values = StringArray::from(eps.iter().flat_map(|e| e.tasks.iter().map(|s| s.as_str())).collect::<Vec<_>>());
        let offsets = OffsetBuffer::from_lengths(eps.iter().map(|e| e.tasks.len()));
        let item = Arc::new(Field::new("element", DataType::Utf8, true));
        let tasks_col: ArrayRef = Arc::new(ListArray::new(item.clone(), offsets, Arc::new(task_values), None));
        let mut fields = vec![Field::new("episode_index", DataType::Int64, true), Field::new("tasks", DataType::List(item), true)];
        let mut cols: Vec<ArrayRef> = vec![ints(&|e| e.index), tasks_col];
        let add_int = |name: String, a: ArrayRef, fields: &mut Vec<Field>, cols: &mut Vec<ArrayRef>| {
            fields.push(Field::new(name, DataType::Int64, true));
            cols.push(a);
        };
        add_int("length".into(), ints(&|e| e.length as i64), &mut fields, &mut cols);
        add_int("data/chunk_index".into(), ints(&|_| 0), &mut fields, &mut cols);
        add_int("data/file_index".into(), ints(&|_| 0), &mut fields, &mut cols);
        add_int("dataset_from_index".into(), ints(&|e| e.from as i64), &mut fields, &mut cols);
        add_int("dataset_to_index".into(), ints(&|e| (e.from + e.length) as i64), &mut fields, &mut cols);
        let video_cameras = self.video_cameras();
        for key in &video_cameras {
            add_int(format!("videos/{key}/chunk_index"), ints(&|_| 0), &mut fields, &mut cols);
            add_int(format!("videos/{key}/file_index"), ints(&|_| 0), &mut fields, &mut cols);
            fields.push(Field::new(format!("videos/{key}/from_timestamp"), DataType::Float64, true));
            cols.push(floats(&|e| e.from as f64 / fps));
            fields.push(Field::new(format!("videos/{key}/to_timestamp"), DataType::Float64, true));
            cols.push(floats(&|e| (e.from + e.length) as f64 / fps));
        }
        add_int("meta/episodes/chunk_index".into(), ints(&|_| 0), &mut fields, &mut cols);
        add_int("meta/episodes/file_index".into(), ints(&|_| 0), &mut fields, &mut cols);
        let batch = RecordBatch::try_new(Arc::new(Schema::new(fields)), cols).map_err(|e| werr(&ep_path, e.to_string()))?;
        Self::write_parquet(&ep_path, batch)
    }

    /// `meta/stats.json`: LeRobot's statistics of every numeric feature and camera.
    fn write_stats(&self, image_stats_of: Vec<Value>) -> Result<()> {
        let n = self.frame_index.len();
        let index = self.global_index();
        let mut stats = serde_json::Map::new();
        let mut numeric = |key: &str, values: &[f64], dim: usize| -> Result<()> {
            let mut s = RunningStats::new(dim);
            for row in values.chunks(dim) {
                s.push(row);
            }
            let k = s.finish(None)?;
            let mut m = serde_json::Map::new();
            m.insert("min".into(), json!(k.min));
            m.insert("max".into(), json!(k.max));
            m.insert("mean".into(), json!(k.mean));
            m.insert("std".into(), json!(k.std));
            m.insert("count".into(), json!([s.count()]));
            for (name, q) in [("q01", 0.01), ("q10", 0.10), ("q50", 0.50), ("q90", 0.90), ("q99", 0.99)] {
                m.insert(name.into(), json!(s.quantile(q)));
            }
            stats.insert(key.to_string(), Value::Object(m));
            Ok(())
        };
        if n > 0 {
            if let Some(d) = self.cfg.state_dim {
                numeric("observation.state", &self.state.iter().map(|&x| x as f64).collect::<Vec<_>>(), d)?;
            }
            numeric("action", &self.action.iter().map(|&x| x as f64).collect::<Vec<_>>(), self.cfg.action_dim)?;
            numeric("timestamp", &self.timestamp.iter().map(|&x| x as f64).collect::<Vec<_>>(), 1)?;
            for (name, v) in [("frame_index", &self.frame_index), ("episode_index", &self.episode_index), ("index", &index), ("task_index", &self.task_index)] {
                numeric(name, &v.iter().map(|&x| x as f64).collect::<Vec<_>>(), 1)?;
            }
        }
        if n > 0 {
            for ((key, _, _), st) in self.cfg.cameras.iter().zip(image_stats_of) {
                stats.insert(key.clone(), st);
            }
        }
        let stats_path = self.root.join("meta/stats.json");
        starvla_core::atomic::write_atomic(&stats_path, serde_json::to_string_pretty(&Value::Object(stats)).unwrap().as_bytes())
    }

    /// `meta/info.json`: the features, counts and file layout.
    fn write_info(&self) -> Result<()> {
        let n = self.frame_index.len();
        let video_cameras = self.video_cameras();
        let mut features = serde_json::Map::new();
        for (key, h, w) in &self.cfg.cameras {
            if self.cfg.codec == VideoCodec::Png {
                features.insert(key.clone(), json!({"dtype": "image", "shape": [h, w, 3], "names": ["height", "width", "channels"]}));
                continue;
            }
            features.insert(
                key.clone(),
                json!({"dtype": "video", "shape": [h, w, 3], "names": ["height", "width", "channels"],
                       "info": {"video.height": h, "video.width": w,
                                "video.codec": match self.cfg.codec { VideoCodec::Av1 => "av1", VideoCodec::H264 => "h264", VideoCodec::Png => "png" },
                                "video.pix_fmt": "yuv420p", "video.is_depth_map": false, "video.fps": self.cfg.fps,
                                "video.channels": 3, "has_audio": false}}),
            );
        }
        if let Some(d) = self.cfg.state_dim {
            features.insert("observation.state".into(), json!({"dtype": "float32", "shape": [d], "names": null}));
        }
        features.insert("action".into(), json!({"dtype": "float32", "shape": [self.cfg.action_dim], "names": null}));
        features.insert("timestamp".into(), json!({"dtype": "float32", "shape": [1], "names": null}));
        for k in ["frame_index", "episode_index", "index", "task_index"] {
            features.insert(k.into(), json!({"dtype": "int64", "shape": [1], "names": null}));
        }
        let info = json!({
            "codebase_version": "v3.0",
            "robot_type": self.cfg.robot_type,
            "total_episodes": self.episodes.len(),
            "total_frames": n,
            "total_tasks": self.tasks.len(),
            "chunks_size": 1000,
            "data_files_size_in_mb": 100,
            "video_files_size_in_mb": 200,
            "fps": self.cfg.fps,
            "splits": {"train": format!("0:{}", self.episodes.len())},
            "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
            "video_path": if video_cameras.is_empty() { Value::Null } else { json!("videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4") },
            "features": features,
        });
        let info_path = self.root.join("meta/info.json");
        starvla_core::atomic::write_atomic(&info_path, serde_json::to_string_pretty(&info).unwrap().as_bytes())
    }
}
