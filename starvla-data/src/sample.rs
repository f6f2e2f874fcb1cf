//! Frames of a dataset as core [`Example`]s: camera images (resized as configured), the task as
//! instruction, state, an action chunk, the robot tag; optionally normalised per key.

use starvla_core::config::VlaDataConfig;
use starvla_core::normalize::Normalizer;
use starvla_core::{Error, Example, Matrix, Result};

use crate::lerobot::LeRobotDataset;
use crate::resize::{Filter, resize};

/// StarVLA's `action_mode`: how stored (absolute) actions become training targets, using the
/// state at the current frame `s0` as anchor (StarVLA's `_apply_action_mode`):
/// - `abs`: unchanged;
/// - `delta`: row 0 is `a0 - s0`, row k is `a_k - a_(k-1)`;
/// - `rel`: every row is `a_k - s0`.
///
/// It is applied after end-of-episode padding, to each action slice that has a state slice of the
/// same name (or one named by `action_mode_state_map`), restricted to `action_mode_apply_keys`
/// when given. Without `meta/modality.json` the whole action pairs with `observation.state` when
/// their widths agree.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActionMode {
    Abs,
    Delta,
    Rel,
}

impl ActionMode {
    /// StarVLA's names (`abs`/`absolute`/`raw`, `delta`, `rel`/`relative`); absent or empty = `abs`.
    pub fn parse(s: Option<&str>) -> Result<Self> {
        match s.map(|s| s.to_ascii_lowercase()).as_deref() {
            None | Some("") | Some("abs") | Some("absolute") | Some("raw") => Ok(ActionMode::Abs),
            Some("delta") => Ok(ActionMode::Delta),
            Some("rel") | Some("relative") => Ok(ActionMode::Rel),
            Some(other) => Err(Error::config("config", "datasets.vla_data.action_mode", format!("`{other}` is not one of abs, delta, rel"))),
        }
    }
}

/// What a sample holds.
#[derive(Debug, Clone, PartialEq)]
pub struct SampleOptions {
    /// Action chunk length `T` (delta indices `0..T`).
    pub action_horizon: usize,
    /// The stored actions are deltas: past the episode end the chunk is padded with zeros
    /// instead of the last action. A modality.json slice's `absolute` flag overrides this.
    pub delta_actions: bool,
    /// StarVLA's conversion of the chunk (see [`ActionMode`]).
    pub action_mode: ActionMode,
    /// Action slice names the mode applies to (`action.` prefix optional); `None` = all.
    pub action_mode_apply_keys: Option<Vec<String>>,
    /// Action slice name -> state slice name (prefixes optional) when the names differ.
    pub action_mode_state_map: std::collections::BTreeMap<String, String>,
    pub include_state: bool,
    /// Resize every camera image to `[H, W]` (Pillow's bicubic, as StarVLA); `None` keeps the size.
    pub image_size: Option<[usize; 2]>,
    /// The embodiment tag written into each example.
    pub robot_tag: String,
    /// Pad actions (zeros, with `action_mask` false on the padding) and states (zeros) to these
    /// widths, so that embodiments of different dims share a batch; `None` keeps the dims.
    pub pad_action_dim: Option<usize>,
    pub pad_state_dim: Option<usize>,
}

impl Default for SampleOptions {
    fn default() -> Self {
        Self {
            action_horizon: 16,
            delta_actions: false,
            action_mode: ActionMode::Abs,
            action_mode_apply_keys: None,
            action_mode_state_map: Default::default(),
            include_state: false,
            image_size: None,
            robot_tag: String::new(),
            pad_action_dim: None,
            pad_state_dim: None,
        }
    }
}

impl SampleOptions {
    /// From `datasets.vla_data` and the head's action horizon. Images are resized to
    /// `obs_image_size`, or to 224x224 when it is absent (StarVLA resizes every image to 224).
    pub fn from_config(cfg: &VlaDataConfig, action_horizon: usize, robot_tag: &str) -> Result<Self> {
        Ok(Self {
            action_horizon,
            action_mode: ActionMode::parse(cfg.action_mode.as_deref())?,
            action_mode_apply_keys: cfg.action_mode_apply_keys.clone(),
            action_mode_state_map: cfg.action_mode_state_map.clone().unwrap_or_default(),
            include_state: cfg.include_state,
            image_size: Some(cfg.image_size()),
            robot_tag: robot_tag.to_string(),
            ..Default::default()
        })
    }
}

fn strip(name: &str, prefix: &str) -> String {
    name.strip_prefix(prefix).unwrap_or(name).to_string()
}

/// Column ranges `(action_range, state_range)` in the concatenated action / state vectors that
/// the action mode converts; an error when a named key has no partner or widths disagree.
pub fn mode_pairs(ds: &LeRobotDataset, opts: &SampleOptions) -> Result<Vec<(std::ops::Range<usize>, std::ops::Range<usize>)>> {
    if opts.action_mode == ActionMode::Abs {
        return Ok(Vec::new());
    }
    let cfg_err = |key: &str, m: String| Error::config("config", format!("datasets.vla_data.{key}"), m);
    let offsets = |slices: &[crate::lerobot::modality::Slice]| -> Vec<(String, std::ops::Range<usize>)> {
        let mut at = 0;
        slices
            .iter()
            .map(|s| {
                let r = at..at + (s.end - s.start);
                at = r.end;
                (s.name.clone(), r)
            })
            .collect()
    };
    let (actions, states) = (offsets(&ds.keys.action), offsets(&ds.keys.state));
    if !ds.keys.from_modality_json {
        // Whole `action` against whole `observation.state`.
        let (a, s) = (ds.keys.action_dim(), ds.keys.state_dim());
        if a != s || s == 0 {
            return Err(cfg_err(
                "action_mode",
                format!("{}: `{:?}` needs a state as wide as the action ({a} vs {s}); add meta/modality.json slices", ds.root().display(), opts.action_mode),
            ));
        }
        return Ok(vec![(0..a, 0..s)]);
    }
    let map: std::collections::BTreeMap<String, String> = opts.action_mode_state_map.iter().map(|(k, v)| (strip(k, "action."), strip(v, "state."))).collect();
    let explicit = opts.action_mode_apply_keys.is_some();
    let keys: Vec<String> = match &opts.action_mode_apply_keys {
        Some(k) => k.iter().map(|k| strip(k, "action.")).collect(),
        None => actions.iter().map(|(n, _)| n.clone()).collect(),
    };
    let mut out = Vec::new();
    for key in keys {
        let Some((_, ar)) = actions.iter().find(|(n, _)| *n == key) else {
            return Err(cfg_err("action_mode_apply_keys", format!("`{key}` is not an action slice of {}", ds.root().display())));
        };
        let partner = map.get(&key).cloned().unwrap_or_else(|| key.clone());
        match states.iter().find(|(n, _)| *n == partner) {
            Some((_, sr)) if sr.len() == ar.len() => out.push((ar.clone(), sr.clone())),
            Some((_, sr)) => return Err(cfg_err("action_mode_state_map", format!("action `{key}` has {} values, state `{partner}` {}", ar.len(), sr.len()))),
            None if explicit || map.contains_key(&key) => {
                return Err(cfg_err("action_mode_state_map", format!("action `{key}` has no state slice `{partner}`")));
            }
            None => {} // StarVLA skips actions without a state partner.
        }
    }
    if out.is_empty() {
        return Err(cfg_err("action_mode", format!("no action slice of {} has a state slice of the same name", ds.root().display())));
    }
    Ok(out)
}

/// The action chunk of frame `index` as training sees it: padded past the episode end, then
/// converted by the action mode.
pub fn action_chunk(ds: &LeRobotDataset, index: usize, opts: &SampleOptions) -> Result<Matrix> {
    let mut a = ds.action_chunk(index, opts.action_horizon, !opts.delta_actions)?;
    let pairs = mode_pairs(ds, opts)?;
    if pairs.is_empty() {
        return Ok(a);
    }
    let s0 = ds.state(index)?.expect("mode_pairs checked the state");
    let raw = a.clone();
    for (ar, sr) in pairs {
        for k in 0..a.rows() {
            for (j, sj) in ar.clone().zip(sr.clone()) {
                let anchor = match opts.action_mode {
                    ActionMode::Delta if k > 0 => raw.get(k - 1, j),
                    _ => s0.get(0, sj),
                };
                a.row_mut(k)[j] = raw.get(k, j) - anchor;
            }
        }
    }
    Ok(a)
}

/// The raw (un-normalised) example of frame `index`.
pub fn sample(ds: &LeRobotDataset, index: usize, opts: &SampleOptions) -> Result<Example> {
    let info = ds.frame_info(index)?;
    let mut images = ds.images(index)?;
    if let Some([h, w]) = opts.image_size {
        images = images.iter().map(|im| resize(im, w, h, Filter::Bicubic)).collect();
    }
    let action = action_chunk(ds, index, opts)?;
    let mut ex = Example::new(images, info.task).with_action(action).with_robot_tag(opts.robot_tag.clone());
    if opts.include_state {
        ex.state = Some(ds.state(index)?.ok_or_else(|| Error::Parse {
            file: ds.root().join("meta/info.json").display().to_string(),
            message: "include_state is set but the dataset has no state (observation.state or modality.json state)".into(),
        })?);
    }
    pad(&mut ex, opts)?;
    Ok(ex)
}

/// [`sample`] with the action (and state) normalised by `norm`, then padded as `opts` says.
pub fn sample_normalized(ds: &LeRobotDataset, index: usize, opts: &SampleOptions, norm: &Normalizer) -> Result<Example> {
    let mut ex = sample(ds, index, &SampleOptions { pad_action_dim: None, pad_state_dim: None, ..opts.clone() })?;
    if let Some(a) = ex.action.as_mut() {
        norm.action.normalize(a)?;
    }
    if let (Some(s), Some(n)) = (ex.state.as_mut(), norm.state.as_ref()) {
        n.normalize(s)?;
    }
    pad(&mut ex, opts)?;
    Ok(ex)
}

/// Pads action (with mask) and state to the widths of `opts`.
fn pad(ex: &mut Example, opts: &SampleOptions) -> Result<()> {
    if let (Some(d), Some(a)) = (opts.pad_action_dim, ex.action.as_ref()) {
        let (m, mask) = a.pad_cols(d, 0.0)?;
        ex.action = Some(m);
        ex.action_mask = Some(mask);
    }
    if let (Some(d), Some(s)) = (opts.pad_state_dim, ex.state.as_ref()) {
        ex.state = Some(s.pad_cols(d, 0.0)?.0);
    }
    Ok(())
}
