//! DDPG updates per second of the learner's training step at batch 256 (HER) and 1,280
//! (256 with 4 GER goals each), FetchPush dimensions, burn's flex CPU backend.
//!
//! `cargo bench --workspace --bench ddpg_update` prints one JSON line per batch size, on
//! rayon's pool (`RAYON_NUM_THREADS`, one thread per core by default);
//! `learner/bench/compare_torch.sh` puts them beside the same update in PyTorch. Under
//! `cargo test` it runs a few updates only, as a smoke test. `LEARNER_BENCH_DEVICE=vulkan`
//! (a build with `--features learner/vulkan`) runs it on the GPU instead.

use std::time::Instant;

use burn::prelude::Device;
use learner::batch::Dims;
use learner::batch::TrainBatch;
use learner::config::LearnerConfig;
use learner::ddpg::Ddpg;
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};

/// mimalloc keeps freed activation buffers for the next update (see learner/Cargo.toml).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

const DIMS: Dims = Dims {
    obs: 25,
    goal: 3,
    action: 4,
};

fn batch(rows: usize, rng: &mut SmallRng) -> TrainBatch {
    let mut f = |n: usize| {
        (0..n)
            .map(|_| rng.random::<f32>() * 2.0 - 1.0)
            .collect::<Vec<f32>>()
    };
    TrainBatch {
        rows,
        dims: DIMS,
        observations: f(rows * DIMS.obs),
        next_observations: f(rows * DIMS.obs),
        goals: f(rows * DIMS.goal),
        actions: f(rows * DIMS.action),
        rewards: (0..rows).map(|i| -((i % 2) as f32)).collect(),
        positive_rewards: false,
    }
}

/// The device and its name in the output, from LEARNER_BENCH_DEVICE (default flex).
fn device() -> (Device, &'static str) {
    match std::env::var("LEARNER_BENCH_DEVICE").as_deref() {
        Ok("flex") | Err(_) => (Device::flex(), "burn-flex"),
        #[cfg(feature = "vulkan")]
        Ok("vulkan") => (
            Device::vulkan(burn::tensor::DeviceKind::DefaultDevice),
            "burn-vulkan",
        ),
        Ok(other) => {
            eprintln!(
                "ddpg_update: LEARNER_BENCH_DEVICE={other} is not one this build has \
                 (flex; vulkan with --features learner/vulkan)"
            );
            std::process::exit(2)
        }
    }
}

fn main() {
    let full = std::env::args().any(|a| a == "--bench");
    let (device, name) = device();
    let mut rng = SmallRng::seed_from_u64(1);
    for rows in [256, 1280] {
        let mut ddpg = Ddpg::new(LearnerConfig::default(), DIMS, &device);
        let batches: Vec<TrainBatch> = (0..4).map(|_| batch(rows, &mut rng)).collect();
        let (warmup, measured) = if full {
            (20, if rows == 256 { 400 } else { 100 })
        } else {
            (1, 2)
        };
        for b in batches.iter().cycle().take(warmup) {
            ddpg.update(b);
        }
        let start = Instant::now();
        for b in batches.iter().cycle().take(measured) {
            ddpg.update(b);
        }
        let per_s = measured as f64 / start.elapsed().as_secs_f64();
        let threads = rayon::current_num_threads();
        println!(
            "{{\"impl\": \"{name}\", \"threads\": {threads}, \"batch\": {rows}, \"updates_per_s\": {per_s:.1}}}"
        );
    }
}
