//! # starvla-serve
//!
//! The policy server benchmark and robot processes talk to (protocol: `starvla-serve/README.md`): WebSocket binary
//! frames of msgpack with msgpack-numpy arrays, a metadata message on connect, StarVLA's
//! envelope (`type`, `request_id`, `payload`) and openpi's `infer(obs)`, actions un-normalised on
//! the server with the checkpoint's statistics, `server_timing` in every reply and
//! `GET /healthz` on the same port.
//!
//! ```no_run
//! use starvla_serve::{client::PolicyClient, predictor::StandIn, server::{RunningServer, ServerConfig}};
//! use starvla_core::example::{Example, RgbImage};
//!
//! let server = RunningServer::spawn(StandIn::new(8, 7, &["franka"]), ServerConfig::default(), "127.0.0.1:0".parse().unwrap(), 2).unwrap();
//! let mut client = PolicyClient::connect(&server.url(), None).unwrap();
//! let ex = Example::new(vec![RgbImage::filled(224, 224, [10, 20, 30])], "pick up the block");
//! let pred = client.predict(&[ex], None).unwrap();
//! assert_eq!(pred.actions[0].shape(), [8, 7]);
//! ```

pub mod alloc;
pub mod batching;
pub mod client;
pub mod error;
pub mod numpy;
pub mod predictor;
pub mod protocol;
pub mod server;
pub mod ws;

pub use error::{Error, Result};
