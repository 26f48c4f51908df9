//! Updates per second of the learner's training step, per algorithm (DDPG, SAC, TQC) and
//! rows per batch, FetchPush dimensions, burn's flex CPU backend.
//!
//! `cargo bench --workspace --bench update [-- --algos ddpg,sac,tqc --rows 256,1280]` (those
//! are the defaults)
//! prints one JSON line per algorithm and batch size, on rayon's pool (`RAYON_NUM_THREADS`,
//! one thread per core by default); `learner/bench/compare_torch.sh` puts them beside the
//! same updates in PyTorch. Each measurement runs for `--seconds` (default 3) after a
//! warm-up. Under `cargo test` it runs two updates of each, as a smoke test.
//! `LEARNER_BENCH_DEVICE=vulkan` (a build with `--features learner/vulkan`) runs it on the
//! GPU instead.

use std::time::{Duration, Instant};

use burn::prelude::Device;
use learner::agent;
use learner::batch::Dims;
use learner::batch::TrainBatch;
use learner::config::{Algo, LearnerConfig};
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
        Ok(other) => fail(&format!(
            "LEARNER_BENCH_DEVICE={other} is not one this build has (flex; vulkan with \
             --features learner/vulkan)"
        )),
    }
}

fn fail(why: &str) -> ! {
    eprintln!("update bench: {why}");
    std::process::exit(2)
}

/// What to measure: `--algos`, `--rows`, `--seconds` (cargo's own `--bench` is skipped).
struct Plan {
    algos: Vec<Algo>,
    rows: Vec<usize>,
    seconds: f64,
    full: bool,
}

fn plan() -> Plan {
    let mut p = Plan {
        algos: vec![Algo::Ddpg, Algo::Sac, Algo::Tqc],
        rows: vec![256, 1280],
        seconds: 3.0,
        full: false,
    };
    let mut args = std::env::args().skip(1);
    while let Some(arg) = args.next() {
        let mut value = || {
            args.next()
                .unwrap_or_else(|| fail(&format!("{arg} needs a value")))
        };
        match arg.as_str() {
            "--bench" => p.full = true,
            "--algos" => {
                p.algos = value()
                    .split(',')
                    .map(|a| {
                        clap::ValueEnum::from_str(a, true).unwrap_or_else(|_| {
                            fail(&format!("--algos: {a} is not ddpg, sac or tqc"))
                        })
                    })
                    .collect()
            }
            "--rows" => {
                p.rows = value()
                    .split(',')
                    .map(|r| match r.parse() {
                        Ok(n) if n > 0 => n,
                        _ => fail(&format!("--rows: {r} is not a positive count")),
                    })
                    .collect()
            }
            "--seconds" => {
                p.seconds = value()
                    .parse()
                    .unwrap_or_else(|_| fail("--seconds takes a number"))
            }
            // cargo test passes its own flags to a harness=false target.
            _ => {}
        }
    }
    p
}

fn main() {
    let plan = plan();
    let (device, name) = device();
    let mut rng = SmallRng::seed_from_u64(1);
    for &algo in &plan.algos {
        for &rows in &plan.rows {
            let config = LearnerConfig::defaults(algo);
            let mut agent = agent::fresh(config, DIMS, &device, 1);
            let batches: Vec<TrainBatch> = (0..4).map(|_| batch(rows, &mut rng)).collect();
            let (warmup, least, budget) = if plan.full {
                (5, 5, Duration::from_secs_f64(plan.seconds))
            } else {
                (1, 2, Duration::ZERO)
            };
            let mut cycle = batches.iter().cycle();
            for b in cycle.by_ref().take(warmup) {
                agent.update(b);
            }
            let start = Instant::now();
            let mut measured = 0u32;
            while measured < least || start.elapsed() < budget {
                agent.update(cycle.next().expect("a cycle never ends"));
                measured += 1;
            }
            let per_s = measured as f64 / start.elapsed().as_secs_f64();
            let threads = rayon::current_num_threads();
            println!(
                "{{\"impl\": \"{name}\", \"algo\": \"{}\", \"threads\": {threads}, \"batch\": {rows}, \"updates\": {measured}, \"updates_per_s\": {per_s:.2}}}",
                algo.name()
            );
        }
    }
}
