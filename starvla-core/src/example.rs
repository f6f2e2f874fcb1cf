//! The raw I/O unit of every framework: what a robot, a simulator or a dataset sends.
//!
//! StarVLA's example dict (`image`, `lang`, `state`, `action`, `robot_tag`) as a typed struct.
//! Training and inference take the same type; inference simply leaves `action` empty.

use crate::error::{Error, Result};

/// An RGB8 image, row-major `H x W x 3`.
#[derive(Clone, PartialEq, Eq)]
pub struct RgbImage {
    width: usize,
    height: usize,
    data: Vec<u8>,
}

impl std::fmt::Debug for RgbImage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "RgbImage({}x{})", self.width, self.height)
    }
}

impl RgbImage {
    /// Wraps `H x W x 3` bytes; fails when the length does not match.
    pub fn new(width: usize, height: usize, data: Vec<u8>) -> Result<Self> {
        if width == 0 || height == 0 {
            return Err(Error::Input(format!("image of size {width}x{height} is empty")));
        }
        if data.len() != width * height * 3 {
            return Err(Error::Input(format!("image {width}x{height}x3 needs {} bytes, got {}", width * height * 3, data.len())));
        }
        Ok(Self { width, height, data })
    }

    /// An image filled with one colour.
    pub fn filled(width: usize, height: usize, rgb: [u8; 3]) -> Self {
        let data = rgb.iter().copied().cycle().take(width * height * 3).collect();
        Self { width, height, data }
    }

    pub fn width(&self) -> usize {
        self.width
    }

    pub fn height(&self) -> usize {
        self.height
    }

    /// Row-major `H x W x 3` bytes.
    pub fn as_bytes(&self) -> &[u8] {
        &self.data
    }

    pub fn into_bytes(self) -> Vec<u8> {
        self.data
    }

    /// The pixel at column `x`, row `y`.
    pub fn pixel(&self, x: usize, y: usize) -> [u8; 3] {
        let i = (y * self.width + x) * 3;
        [self.data[i], self.data[i + 1], self.data[i + 2]]
    }
}

/// A dense row-major f32 matrix `[rows, cols]`: a state `[1, D]` or an action chunk `[T, D]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Matrix {
    rows: usize,
    cols: usize,
    data: Vec<f32>,
}

impl Matrix {
    /// Wraps row-major data; fails when the length does not match.
    pub fn new(rows: usize, cols: usize, data: Vec<f32>) -> Result<Self> {
        if data.len() != rows * cols {
            return Err(Error::Input(format!("matrix [{rows}, {cols}] needs {} values, got {}", rows * cols, data.len())));
        }
        Ok(Self { rows, cols, data })
    }

    /// From a list of equally long rows.
    pub fn from_rows(rows: &[Vec<f32>]) -> Result<Self> {
        let cols = rows.first().map_or(0, |r| r.len());
        if let Some((i, r)) = rows.iter().enumerate().find(|(_, r)| r.len() != cols) {
            return Err(Error::Input(format!("row {i} has {} values, row 0 has {cols}", r.len())));
        }
        Ok(Self { rows: rows.len(), cols, data: rows.concat() })
    }

    pub fn zeros(rows: usize, cols: usize) -> Self {
        Self { rows, cols, data: vec![0.0; rows * cols] }
    }

    pub fn rows(&self) -> usize {
        self.rows
    }

    pub fn cols(&self) -> usize {
        self.cols
    }

    pub fn shape(&self) -> [usize; 2] {
        [self.rows, self.cols]
    }

    pub fn as_slice(&self) -> &[f32] {
        &self.data
    }

    pub fn as_mut_slice(&mut self) -> &mut [f32] {
        &mut self.data
    }

    pub fn into_vec(self) -> Vec<f32> {
        self.data
    }

    pub fn row(&self, r: usize) -> &[f32] {
        &self.data[r * self.cols..(r + 1) * self.cols]
    }

    pub fn row_mut(&mut self, r: usize) -> &mut [f32] {
        &mut self.data[r * self.cols..(r + 1) * self.cols]
    }

    pub fn get(&self, r: usize, c: usize) -> f32 {
        self.data[r * self.cols + c]
    }

    /// Pads (with `value`) or fails to reach `cols` columns; returns the per-column validity mask.
    /// Cross-embodiment batches pad every action to one width and let the loss honour the mask.
    pub fn pad_cols(&self, cols: usize, value: f32) -> Result<(Matrix, Vec<bool>)> {
        if cols < self.cols {
            return Err(Error::Input(format!("cannot pad {} columns down to {cols}", self.cols)));
        }
        let mut out = Matrix::zeros(self.rows, cols);
        for r in 0..self.rows {
            let row = out.row_mut(r);
            row[..self.cols].copy_from_slice(self.row(r));
            row[self.cols..].fill(value);
        }
        let mask = (0..cols).map(|c| c < self.cols).collect();
        Ok((out, mask))
    }
}

/// One raw example: exactly what a robot sends (plus the action chunk when training).
#[derive(Debug, Clone, PartialEq)]
pub struct Example {
    /// One RGB image per camera, in the camera order the model was trained with.
    pub images: Vec<RgbImage>,
    /// The language instruction.
    pub instruction: String,
    /// Proprioceptive state `[1, D_state]`, when the config includes state.
    pub state: Option<Matrix>,
    /// The normalised action chunk `[T, D_action]` (training only).
    pub action: Option<Matrix>,
    /// Per action dimension: `true` where the dimension is real, `false` where it is padding.
    /// `None` means every dimension is real.
    pub action_mask: Option<Vec<bool>>,
    /// The embodiment tag (a key of `dataset_statistics.json`).
    pub robot_tag: String,
}

impl Example {
    /// An inference example: images and instruction only.
    pub fn new(images: Vec<RgbImage>, instruction: impl Into<String>) -> Self {
        Self { images, instruction: instruction.into(), state: None, action: None, action_mask: None, robot_tag: String::new() }
    }

    pub fn with_state(mut self, state: Matrix) -> Self {
        self.state = Some(state);
        self
    }

    pub fn with_action(mut self, action: Matrix) -> Self {
        self.action = Some(action);
        self
    }

    pub fn with_robot_tag(mut self, tag: impl Into<String>) -> Self {
        self.robot_tag = tag.into();
        self
    }

    /// The action chunk, or an error naming the example when a training example lacks it.
    pub fn require_action(&self, index: usize) -> Result<&Matrix> {
        self.action.as_ref().ok_or_else(|| Error::Input(format!("example {index} has no `action` (needed for training)")))
    }

    /// Checks internal consistency: non-empty images, state `[1, D]`, mask length.
    pub fn validate(&self, index: usize) -> Result<()> {
        if self.images.is_empty() {
            return Err(Error::Input(format!("example {index}: `image` is empty")));
        }
        if let Some(state) = &self.state
            && state.rows() != 1
        {
            return Err(Error::Input(format!("example {index}: `state` must be [1, D], got {:?}", state.shape())));
        }
        if let (Some(mask), Some(action)) = (&self.action_mask, &self.action)
            && mask.len() != action.cols()
        {
            return Err(Error::Input(format!("example {index}: action mask has {} entries, action has {} dims", mask.len(), action.cols())));
        }
        Ok(())
    }
}

/// Checks that all examples of a batch agree on camera count, state and action shapes.
pub fn validate_batch(examples: &[Example]) -> Result<()> {
    let Some(first) = examples.first() else {
        return Err(Error::Input("empty batch".into()));
    };
    for (i, ex) in examples.iter().enumerate() {
        ex.validate(i)?;
        if ex.images.len() != first.images.len() {
            return Err(Error::Input(format!("example {i} has {} images, example 0 has {}", ex.images.len(), first.images.len())));
        }
        let shape = |m: &Option<Matrix>| m.as_ref().map(|m| m.shape());
        if shape(&ex.state) != shape(&first.state) {
            return Err(Error::Input(format!("example {i} state shape {:?} differs from example 0's {:?}", shape(&ex.state), shape(&first.state))));
        }
        if shape(&ex.action) != shape(&first.action) {
            return Err(Error::Input(format!("example {i} action shape {:?} differs from example 0's {:?}", shape(&ex.action), shape(&first.action))));
        }
    }
    Ok(())
}
