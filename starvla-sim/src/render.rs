//! Offscreen RGB rendering of a model camera through EGL (`mujoco-rs`' `renderer`): Mesa llvmpipe
//! on a CPU machine, the NVIDIA driver on a GPU machine (`MUJOCO_GL=egl` in Python terms; no X
//! display is needed).
//!
//! Images come out top row first (`mujoco-rs` flips OpenGL's bottom-up read, as gymnasium's
//! `MujocoRenderer` does), `H x W x 3` bytes, as a starvla [`RgbImage`].

use std::path::Path;

use mujoco_rs::prelude::*;
use mujoco_rs::renderer::MjRenderer;
use starvla_core::RgbImage;

use crate::error::{Result, SimError};
use crate::physics::{Kind, Physics};

/// An offscreen renderer bound to one fixed camera of one model.
pub struct Renderer {
    inner: MjRenderer,
    width: usize,
    height: usize,
    camera: String,
}

impl Renderer {
    /// A `width x height` renderer for the camera named `camera` of `physics`' model. The model's
    /// offscreen buffer is enlarged when it is smaller than the image (gymnasium sets
    /// `vis.global.offwidth/offheight` the same way).
    pub fn new(physics: &mut Physics, camera: &str, width: usize, height: usize) -> Result<Self> {
        let cam = physics.id(Kind::Camera, camera)?;
        {
            let vis = physics.model_mut().vis_mut();
            vis.global.offwidth = vis.global.offwidth.max(width as i32);
            vis.global.offheight = vis.global.offheight.max(height as i32);
        }
        let inner = MjRenderer::builder().width(width as u32).height(height as u32).camera(MjvCamera::new_fixed(cam)).build(physics.model()).map_err(|e| {
            SimError::Render(format!(
                "{}: could not create a {width}x{height} EGL renderer: {e} \
                     (needs libEGL and a driver: on a CPU machine `apt-get install libegl1 \
                     libegl-mesa0 libgl1-mesa-dri`, see starvla-sim/SYSTEM_PACKAGES.txt)",
                physics.path().display()
            ))
        })?;
        Ok(Self { inner, width, height, camera: camera.to_string() })
    }

    pub fn width(&self) -> usize {
        self.width
    }
    pub fn height(&self) -> usize {
        self.height
    }
    pub fn camera(&self) -> &str {
        &self.camera
    }

    /// Renders the current state of `physics`.
    pub fn render(&mut self, physics: &mut Physics) -> Result<RgbImage> {
        self.inner.sync_data(physics.data_mut()).map_err(|e| SimError::Render(format!("camera `{}`: {e}", self.camera)))?;
        self.inner.render().map_err(|e| SimError::Render(format!("camera `{}`: {e}", self.camera)))?;
        let rgb = self.inner.rgb_flat().ok_or_else(|| SimError::Render("RGB output disabled".into()))?;
        RgbImage::new(self.width, self.height, rgb.to_vec()).map_err(|e| SimError::Render(e.to_string()))
    }
}

/// Rotates an image by 180 degrees (LeRobot flips MetaWorld's `corner2` camera on both axes).
pub fn rotate_180(image: &RgbImage) -> RgbImage {
    let mut out = Vec::with_capacity(image.as_bytes().len());
    for px in image.as_bytes().chunks_exact(3).rev() {
        out.extend_from_slice(px);
    }
    RgbImage::new(image.width(), image.height(), out).expect("same size")
}

/// Writes an image as an 8-bit RGB PNG.
pub fn save_png(image: &RgbImage, path: &Path) -> Result<()> {
    let file = std::fs::File::create(path).map_err(|e| SimError::io(path, e))?;
    let mut encoder = png::Encoder::new(std::io::BufWriter::new(file), image.width() as u32, image.height() as u32);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header().map_err(|e| SimError::Input(format!("{}: {e}", path.display())))?;
    writer.write_image_data(image.as_bytes()).map_err(|e| SimError::Input(format!("{}: {e}", path.display())))?;
    writer.finish().map_err(|e| SimError::Input(format!("{}: {e}", path.display())))?;
    Ok(())
}
