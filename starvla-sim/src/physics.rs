//! MuJoCo 3.17.0 through `mujoco-rs`: one model and its data, looked up by element name.
//!
//! [`Physics`] owns an `MjModel` and its `MjData`. Task code reads and writes the arrays MuJoCo
//! documents (`qpos`, `mocap_pos`, `xpos`, ...) through the typed slices of `mujoco-rs`, and finds
//! bodies, sites, geoms and joints by their MJCF names, as Python's `data.body("hand")` does.

use std::path::{Path, PathBuf};

use mujoco_rs::prelude::*;

use crate::error::{Result, SimError};

/// A MuJoCo model with its simulation data.
pub struct Physics {
    data: MjData<Box<MjModel>>,
    path: PathBuf,
}

/// Element kinds that can be looked up by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Body,
    Site,
    Geom,
    Joint,
    Camera,
    Actuator,
}

impl Kind {
    fn obj(self) -> MjtObjBase {
        match self {
            Kind::Body => MjtObjBase::mjOBJ_BODY,
            Kind::Site => MjtObjBase::mjOBJ_SITE,
            Kind::Geom => MjtObjBase::mjOBJ_GEOM,
            Kind::Joint => MjtObjBase::mjOBJ_JOINT,
            Kind::Camera => MjtObjBase::mjOBJ_CAMERA,
            Kind::Actuator => MjtObjBase::mjOBJ_ACTUATOR,
        }
    }
    fn name(self) -> &'static str {
        match self {
            Kind::Body => "body",
            Kind::Site => "site",
            Kind::Geom => "geom",
            Kind::Joint => "joint",
            Kind::Camera => "camera",
            Kind::Actuator => "actuator",
        }
    }
}

impl Physics {
    /// Loads an MJCF file (its `<include>`s and meshes are resolved relative to it).
    pub fn from_xml(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref().to_path_buf();
        if !path.is_file() {
            return Err(SimError::io(&path, std::io::Error::new(std::io::ErrorKind::NotFound, "MJCF file not found")));
        }
        let model = MjModel::from_xml(&path).map_err(|e| SimError::Model { path: path.clone(), message: e.to_string() })?;
        let data = MjData::try_new(Box::new(model)).map_err(|e| SimError::Model { path: path.clone(), message: e.to_string() })?;
        Ok(Self { data, path })
    }

    /// The MJCF file this model was loaded from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The model (read only).
    pub fn model(&self) -> &MjModel {
        self.data.model()
    }

    /// The model, to change values (never sizes) such as `eq_data`, `site_pos`, `cam_pos`.
    pub fn model_mut(&mut self) -> &mut MjModel {
        // SAFETY: callers change parameter values only; every array keeps its size, so `MjData`'s
        // buffers stay valid for the model.
        unsafe { self.data.model_mut() }
    }

    /// The simulation data.
    pub fn data(&self) -> &MjData<Box<MjModel>> {
        &self.data
    }

    /// The simulation data, mutable.
    pub fn data_mut(&mut self) -> &mut MjData<Box<MjModel>> {
        &mut self.data
    }

    /// The id of the element `name` of `kind`, or an error naming the model and the name.
    pub fn id(&self, kind: Kind, name: &str) -> Result<usize> {
        self.model().name_to_id(kind.obj(), name).ok_or_else(|| SimError::Name {
            model: self.path.display().to_string(),
            kind: kind.name(),
            name: name.to_string(),
        })
    }

    /// `mj_step` `n` times.
    pub fn step(&mut self, n: usize) {
        for _ in 0..n {
            self.data.step();
        }
    }

    /// `mj_step1`: position and velocity stages of a step (collision included), no integration.
    pub fn step1(&mut self) {
        self.data.step1();
    }

    /// `mj_step2`: actuation, acceleration, constraints and integration, after `mj_step1`.
    pub fn step2(&mut self) {
        self.data.step2();
    }

    /// `mj_forward`.
    pub fn forward(&mut self) {
        self.data.forward();
    }

    /// `mj_rnePostConstraint` (gymnasium's MujocoEnv calls it after stepping, so `cfrc_ext` etc.
    /// are current).
    pub fn rne_post_constraint(&mut self) {
        self.data.rne_post_constraint();
    }

    /// `mj_resetData`.
    pub fn reset(&mut self) {
        self.data.reset();
    }

    /// Simulation time in seconds.
    pub fn time(&self) -> f64 {
        self.data.ffi().time
    }

    /// Control time step of one `mj_step`.
    pub fn timestep(&self) -> f64 {
        self.model().opt().timestep
    }

    pub fn qpos(&self) -> &[f64] {
        self.data.qpos()
    }
    pub fn qpos_mut(&mut self) -> &mut [f64] {
        self.data.qpos_mut()
    }
    pub fn qvel(&self) -> &[f64] {
        self.data.qvel()
    }
    pub fn qvel_mut(&mut self) -> &mut [f64] {
        self.data.qvel_mut()
    }
    pub fn ctrl(&self) -> &[f64] {
        self.data.ctrl()
    }
    pub fn ctrl_mut(&mut self) -> &mut [f64] {
        self.data.ctrl_mut()
    }
    pub fn mocap_pos_mut(&mut self) -> &mut [[f64; 3]] {
        self.data.mocap_pos_mut()
    }
    pub fn mocap_quat_mut(&mut self) -> &mut [[f64; 4]] {
        self.data.mocap_quat_mut()
    }
    pub fn mocap_pos(&self) -> &[[f64; 3]] {
        self.data.mocap_pos()
    }
    pub fn mocap_quat(&self) -> &[[f64; 4]] {
        self.data.mocap_quat()
    }

    /// Sets qpos and qvel and runs `mj_forward` (gymnasium's `MujocoEnv.set_state`).
    pub fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<()> {
        let (nq, nv) = (self.qpos().len(), self.qvel().len());
        if qpos.len() != nq || qvel.len() != nv {
            return Err(SimError::Input(format!(
                "{}: state of {} qpos / {} qvel values, the model has {nq} / {nv}",
                self.path.display(),
                qpos.len(),
                qvel.len()
            )));
        }
        self.qpos_mut().copy_from_slice(qpos);
        self.qvel_mut().copy_from_slice(qvel);
        self.forward();
        Ok(())
    }

    /// World position of a body frame (`data.xpos`), by id.
    pub fn body_xpos(&self, id: usize) -> [f64; 3] {
        self.data.xpos()[id]
    }
    /// World position of a body's centre of mass (`data.xipos`), by id.
    pub fn body_xipos(&self, id: usize) -> [f64; 3] {
        self.data.xipos()[id]
    }
    /// World orientation of a body frame (`data.xquat`, w x y z), by id.
    pub fn body_xquat(&self, id: usize) -> [f64; 4] {
        self.data.xquat()[id]
    }
    /// World orientation matrix (row major) of a body frame (`data.xmat`), by id.
    pub fn body_xmat(&self, id: usize) -> [f64; 9] {
        self.data.xmat()[id]
    }
    /// World position of a site (`data.site_xpos`), by id.
    pub fn site_xpos(&self, id: usize) -> [f64; 3] {
        self.data.site_xpos()[id]
    }
    /// Overwrites a site's world position (MetaWorld re-places its goal sites after each step).
    pub fn set_site_xpos(&mut self, id: usize, pos: [f64; 3]) {
        self.data.site_xpos_mut()[id] = pos;
    }
    /// World position of a geom, by id.
    pub fn geom_xpos(&self, id: usize) -> [f64; 3] {
        self.data.geom_xpos()[id]
    }
    /// World orientation matrix (row major) of a geom, by id.
    pub fn geom_xmat(&self, id: usize) -> [f64; 9] {
        self.data.geom_xmat()[id]
    }
    /// World orientation matrix (row major) of a site, by id.
    pub fn site_xmat(&self, id: usize) -> [f64; 9] {
        self.data.site_xmat()[id]
    }
    /// Address of a joint's first value in `qpos`.
    pub fn joint_qposadr(&self, id: usize) -> usize {
        self.model().jnt_qposadr()[id] as usize
    }
    /// Address of a joint's first value in `qvel`.
    pub fn joint_dofadr(&self, id: usize) -> usize {
        self.model().jnt_dofadr()[id] as usize
    }
    /// Number of bodies.
    pub fn nbody(&self) -> usize {
        self.model().ffi().nbody as usize
    }
    /// Name of a body.
    pub fn body_name(&self, id: usize) -> String {
        self.model().id_to_name(MjtObjBase::mjOBJ_BODY, id).unwrap_or("").to_string()
    }

    /// Sets the first `values.len()` numbers of every weld equality's `eq_data` (MetaWorld's
    /// `reset_mocap_welds`, written for MuJoCo 3.3's 11 weld parameters; 3.17 has a 12th,
    /// left as loaded).
    pub fn set_weld_data(&mut self, values: &[f64]) {
        let model = self.model_mut();
        let welds: Vec<usize> = model.eq_type().iter().enumerate().filter(|(_, t)| **t == MjtEq::mjEQ_WELD).map(|(i, _)| i).collect();
        // SAFETY: values only, sizes unchanged.
        let eq = unsafe { model.eq_data_mut() };
        for i in welds {
            eq[i][..values.len()].copy_from_slice(values);
        }
    }

    /// Sets the solver impedance (`solimp`, 5 values) of every equality constraint.
    pub fn set_equality_solimp(&mut self, solimp: [f64; 5]) {
        for row in self.model_mut().eq_solimp_mut() {
            row.copy_from_slice(&solimp);
        }
    }

    /// Contacts of the current state: `(geom1, geom2, efc_address)` each.
    pub fn contacts(&self) -> Vec<(usize, usize, i32)> {
        self.data.contact().iter().map(|c| (c.geom[0] as usize, c.geom[1] as usize, c.efc_address)).collect()
    }

    /// Constraint force of an `efc` row.
    pub fn efc_force(&self, address: usize) -> f64 {
        // SAFETY: read after `mj_step`/`mj_forward`, which compute `efc_force`.
        let force = unsafe { self.data.efc_force() };
        force[address]
    }
}
