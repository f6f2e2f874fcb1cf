//! [`RemotePolicy`]: a policy served by `starvla-serve`, reached through its websocket client.
//! The request carries the example [`crate::policy::InProcess`] gives the policy in process
//! ([`observation_example`]; the image already resized to the training resolution the same way,
//! to send fewer bytes); the server runs the same `starvla_models::policy::Policy`, so both paths
//! execute the same actions.

use rmpv::Value;
use starvla_serve::client::PolicyClient;
use starvla_serve::numpy::map_get;

use crate::error::{Result, SimError};
use starvla_models::policy::training_image;

use crate::policy::{Controller, Observation, observation_example};

/// A connection to a policy server and what its metadata says about the model.
pub struct RemotePolicy {
    client: PolicyClient,
    url: String,
    chunk: usize,
    action_dim: usize,
    state_dim: usize,
    /// The training resolution the server resizes to (`None`: images go as they are).
    image_size: Option<[usize; 2]>,
    unnorm_keys: Vec<String>,
    default_unnorm_key: Option<String>,
    framework: Option<String>,
    ckpt_path: Option<String>,
}

fn rerr(url: &str, e: impl std::fmt::Display) -> SimError {
    SimError::Policy(format!("{url}: {e}"))
}

fn meta_usize(m: &[(Value, Value)], key: &str) -> Option<usize> {
    map_get(m, key).and_then(|v| v.as_u64()).map(|v| v as usize)
}

fn meta_str(m: &[(Value, Value)], key: &str) -> Option<String> {
    map_get(m, key).and_then(|v| v.as_str()).map(str::to_string)
}

impl RemotePolicy {
    /// Connects to `url` (`ws://host:port`) and reads the metadata (`action_chunk_size`,
    /// `model_action_dim`, `model_state_dim`, `available_unnorm_keys`, `training_obs_image_size`).
    pub fn connect(url: &str, api_key: Option<&str>) -> Result<Self> {
        let client = PolicyClient::connect(url, api_key).map_err(|e| rerr(url, e))?;
        let Value::Map(m) = client.metadata() else {
            return Err(rerr(url, "the metadata message is not a map"));
        };
        let missing = |k: &str| rerr(url, format!("the metadata has no `{k}` (is this a starvla-serve policy server?)"));
        let chunk = meta_usize(m, "action_chunk_size").ok_or_else(|| missing("action_chunk_size"))?;
        let action_dim = meta_usize(m, "model_action_dim").ok_or_else(|| missing("model_action_dim"))?;
        let state_dim = meta_usize(m, "model_state_dim").unwrap_or(0);
        let unnorm_keys: Vec<String> = match map_get(m, "available_unnorm_keys") {
            Some(Value::Array(a)) => a.iter().filter_map(|v| v.as_str().map(str::to_string)).collect(),
            _ => Vec::new(),
        };
        let image_size = match map_get(m, "training_obs_image_size") {
            Some(Value::Array(a)) if a.len() == 2 => {
                let side = |i: usize| a[i].as_u64().map(|v| v as usize).ok_or_else(|| rerr(url, "`training_obs_image_size` holds a non-integer"));
                Some([side(0)?, side(1)?])
            }
            Some(Value::Nil) | None => None,
            Some(other) => return Err(rerr(url, format!("`training_obs_image_size` is {other}, expected [H, W]"))),
        };
        let default_unnorm_key = meta_str(m, "default_unnorm_key");
        let framework = meta_str(m, "framework");
        let ckpt_path = meta_str(m, "ckpt_path");
        Ok(Self { client, url: url.to_string(), chunk, action_dim, state_dim, image_size, unnorm_keys, default_unnorm_key, framework, ckpt_path })
    }

    /// The embodiment to un-normalise with: the server's default when it has one, else the
    /// task's robot tag when the checkpoint knows it.
    fn unnorm_key(&self, robot_tag: &str) -> Result<Option<String>> {
        if self.default_unnorm_key.is_some() {
            return Ok(None);
        }
        if self.unnorm_keys.iter().any(|k| k == robot_tag) {
            return Ok(Some(robot_tag.to_string()));
        }
        Err(rerr(
            &self.url,
            format!("the checkpoint's statistics have several embodiments ({}) and none is the task's `{robot_tag}`", self.unnorm_keys.join(", ")),
        ))
    }
}

impl Controller for RemotePolicy {
    fn describe(&self) -> serde_json::Value {
        serde_json::json!({
            "kind": "server",
            "server": self.url,
            "checkpoint": self.ckpt_path,
            "framework": self.framework,
            "action_horizon": self.chunk,
            "model_action_dim": self.action_dim,
            "include_state": self.state_dim > 0,
            "unnorm_keys": self.unnorm_keys,
        })
    }

    fn predict(&mut self, obs: &Observation) -> Result<Vec<Vec<f32>>> {
        let mut ex = observation_example(obs, self.state_dim > 0)?;
        ex.images[0] = training_image(&ex.images[0], self.image_size);
        let key = self.unnorm_key(obs.robot_tag)?;
        let pred = self.client.predict(std::slice::from_ref(&ex), key.as_deref()).map_err(|e| rerr(&self.url, e))?;
        let chunk = pred.actions.into_iter().next().ok_or_else(|| rerr(&self.url, "the reply holds no action chunk"))?;
        let [t, _] = chunk.shape();
        Ok((0..t).map(|r| chunk.row(r).to_vec()).collect())
    }
}
