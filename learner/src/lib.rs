//! The DDPG + HER learner of the KER/GER system.
//!
//! A map of the crate, in the order data flows through it:
//! - [`prefetch`]: minibatches from the replay server's SampleStream, decoded ahead of the
//!   training step;
//! - [`batch`]: a wire batch expanded into training rows (one per goal copy);
//! - [`config`]: every hyper-parameter, defaults from baselines' DDPG+HER;
//! - [`normalizer`]: running mean/std of observations and goals;
//! - [`networks`]: the actor and critic MLPs, polyak averaging, export to the wire layout;
//! - [`ddpg`]: the training step;
//! - [`policy_service`]: serves the newest policy to the actors over gRPC;
//! - [`checkpoint`]: weights, optimisers and normalisers on disk, written atomically;
//! - [`progress`]: eval success against env steps, as CSV and a live line;
//! - [`trainer`]: the loop: a step, a checkpoint and a progress row when due, a stop reason.

pub mod batch;
pub mod checkpoint;
pub mod config;
pub mod ddpg;
pub mod networks;
pub mod normalizer;
pub mod policy_service;
pub mod prefetch;
pub mod progress;
pub mod trainer;
