//! The KER/GER replay server: stores real episodes with their Kaleidoscope (KER)
//! reflections and serves HER + GER relabelled minibatches over gRPC.
//!
//! A map of the crate, in the order data flows through it:
//! - [`task`]: the table of per-task constants (layouts, pivot, θmax, thresholds, GER mode,
//!   workspace);
//! - [`episode`]: validation of a wire episode into the stored form;
//! - [`reflection`]: the maths of one reflection or rotation applied to an episode;
//! - [`kaleidoscope`]: KER, which copies are made of an episode and the workspace check;
//! - [`table`]: the FIFO store counted in transitions;
//! - [`rate_limiter`]: the samples-per-insert limiter between actors and the learner;
//! - [`sampler`]: HER + GER relabelling of a minibatch;
//! - [`stats`]: counters, rates and success rates;
//! - [`metrics`]: the same figures and a few timings for Prometheus (`--metrics-listen`);
//! - [`server`]: the transport-independent core tying these together per task;
//! - [`persistence`]: checkpoints of the whole store, written atomically, checked and
//!   restored at start, falling back to the one before a damaged one;
//! - [`record_file`]: the checksummed framed-record file both checkpoints and the log are;
//! - [`wal`]: the write-ahead log that keeps what was acknowledged since the last checkpoint;
//! - [`checkpointer`]: the interval checkpoint task;
//! - [`service`]: the gRPC service, health, reflection and graceful shutdown;
//! - [`shm`], [`shm_payload`]: the iceoryx2 shared-memory transport beside gRPC, and the
//!   header both languages declare;
//! - [`admin`]: an operator's questions to a running server (`replay stats`, `replay
//!   health`);
//! - [`run`]: one server process (restore, the transports, the checkpoints, shutdown) as
//!   the two calls `main` makes;
//! - [`synthetic`]: Fetch-shaped episodes without MuJoCo, for tests and benchmarks.

pub mod admin;
pub mod checkpointer;
pub mod episode;
pub mod error;
pub mod kaleidoscope;
pub mod metrics;
pub mod persistence;
pub mod rate_limiter;
pub mod record_file;
pub mod reflection;
pub mod run;
pub mod sampler;
pub mod server;
pub mod service;
pub mod shm;
pub mod shm_payload;
pub mod stats;
pub mod synthetic;
pub mod table;
pub mod task;
pub mod wal;
