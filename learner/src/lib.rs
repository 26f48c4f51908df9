//! The learner of the KER/GER system: DDPG + HER (the paper's), SAC or TQC.
//!
//! A map of the crate, in the order data flows through it:
//! - [`prefetch`]: minibatches from the replay server's SampleStream, decoded ahead of the
//!   training step;
//! - [`batch`]: a wire batch expanded into training rows (one per goal copy);
//! - [`config`]: every hyper-parameter, defaults per algorithm;
//! - [`normalizer`]: running mean/std of observations and goals;
//! - [`networks`]: the MLPs and critic ensembles, polyak averaging, the wire layout;
//! - [`agent`]: what the trainer asks of a training step, whichever algorithm (`--algo`),
//!   and its state by name;
//! - [`ddpg`]: DDPG's training step;
//! - [`gaussian_actor`], [`quantile`], [`sac`]: SAC's and TQC's squashed Gaussian actor,
//!   TQC's truncated quantile target and loss, and their training step;
//! - [`denormals`]: flush-to-zero on the threads that compute (subnormals are slow on x86);
//! - [`policy_service`]: serves the newest policy to the actors over gRPC;
//! - [`checkpoint`]: weights, optimisers and normalisers on disk, written atomically with
//!   a digest of every file, and the fallback past a damaged one;
//! - [`export`]: the policy as one safetensors file, for use outside the system;
//! - [`progress`]: eval success against env steps, as CSV and a live line;
//! - [`tensorboard`]: the same rows, with losses and diagnostics, as TensorBoard events;
//! - [`metrics`]: per-update and per-row figures for Prometheus (`--metrics-listen`);
//! - [`wiring`]: the trainer's two interfaces, a source of batches and a sink of policies,
//!   and a source in memory;
//! - [`trainer`]: the loop: a step, a checkpoint and a progress row when due, a stop reason;
//! - [`run`]: one learner process (the run folder, the resume point, the policy service,
//!   the trainer) as the two calls `main` makes.

pub mod agent;
pub mod batch;
pub mod checkpoint;
pub mod config;
pub mod ddpg;
pub mod denormals;
pub mod export;
pub mod gaussian_actor;
pub mod metrics;
pub mod networks;
pub mod normalizer;
pub mod policy_service;
pub mod prefetch;
pub mod progress;
pub mod quantile;
pub mod run;
pub mod sac;
pub mod tensorboard;
pub mod trainer;
pub mod wiring;
