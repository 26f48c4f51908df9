//! HER + GER statistics of the sampler on stored synthetic episodes.

use std::sync::Arc;
use std::sync::atomic::AtomicU64;

use rand::SeedableRng;
use rand::rngs::SmallRng;
use replay::episode::validate;
use replay::sampler::{SamplerConfig, ball_offset, build_batch, reward};
use replay::synthetic;
use replay::table::{StoredEpisode, Table};
use replay::task::{self, GoalAugment, Task};

/// A table of `n` synthetic episodes of `task`, with nothing augmented.
fn table(task: &Task, n: u64) -> Table {
    let table = Table::new(1_000_000, Arc::new(AtomicU64::new(1)));
    let mut rng = SmallRng::seed_from_u64(11);
    for _ in 0..n {
        table.insert(validate(synthetic::episode(task, 50, &mut rng), 1000).unwrap().data, vec![]);
    }
    table
}

fn draw(table: &Table, n: usize, seed: u64) -> Vec<(Arc<StoredEpisode>, usize)> {
    table.draw(n, &mut SmallRng::seed_from_u64(seed)).unwrap()
}

#[test]
fn her_relabels_the_configured_fraction_with_future_achieved_goals() {
    let task = task::find("FetchPush-v4").unwrap();
    let t = table(task, 40);
    let drawn = draw(&t, 20_000, 1);
    let config = SamplerConfig::default();
    let batch = build_batch(task, &config, &drawn, &mut SmallRng::seed_from_u64(2));
    let relabelled = batch.her_relabelled.iter().filter(|&&r| r).count() as f64 / 20_000.0;
    assert!((relabelled - 0.8).abs() < 0.015, "{relabelled}");
    for (i, (ep, step)) in drawn.iter().enumerate() {
        let goal = &batch.goals[i * 3..i * 3 + 3];
        if batch.her_relabelled[i] {
            let found = (step + 1..=ep.data.steps()).any(|f| ep.data.achieved_goal(f) == goal);
            assert!(found, "goal {goal:?} is not an achieved goal after step {step}");
        } else {
            assert_eq!(goal, &ep.data.desired_goal);
        }
    }
    let none = build_batch(task, &SamplerConfig { future_p: 0.0, ..config }, &drawn[..1000], &mut SmallRng::seed_from_u64(3));
    assert!(none.her_relabelled.iter().all(|r| !r));
}

#[test]
fn ger_offsets_fill_the_success_ball_uniformly() {
    let task = task::find("FetchPickAndPlace-v4").unwrap();
    let t = table(task, 40);
    let drawn = draw(&t, 10_000, 4);
    let config = SamplerConfig::default();
    let batch = build_batch(task, &config, &drawn, &mut SmallRng::seed_from_u64(5));
    assert_eq!(batch.goal_copies, 5);
    assert_eq!(batch.goals.len(), 5 * 10_000 * 3);
    let b = 10_000;
    let mut inner = 0usize;
    let mut mean = [0.0f64; 3];
    let mut n = 0usize;
    for c in 1..5 {
        for i in 0..b {
            let base = &batch.goals[i * 3..i * 3 + 3];
            let g = &batch.goals[(c * b + i) * 3..(c * b + i) * 3 + 3];
            let o: Vec<f64> = (0..3).map(|k| (g[k] - base[k]) as f64).collect();
            let r = o.iter().map(|x| x * x).sum::<f64>().sqrt();
            assert!(r <= 0.05 + 1e-6, "offset {r} outside the ball");
            inner += (r < 0.025) as usize;
            for k in 0..3 {
                mean[k] += o[k];
            }
            n += 1;
        }
    }
    // Uniform in volume: an eighth of the offsets fall within half the radius.
    let frac = inner as f64 / n as f64;
    assert!((frac - 0.125).abs() < 0.01, "{frac}");
    for m in mean {
        assert!((m / n as f64).abs() < 0.001, "offsets are centred: {mean:?}");
    }
}

#[test]
fn ball_offset_radius_follows_the_cube_root_law() {
    let mut rng = SmallRng::seed_from_u64(6);
    let n = 50_000;
    let mut below = [0usize; 4];
    for _ in 0..n {
        let r = ball_offset(1.0, &mut rng).iter().map(|x| x * x).sum::<f64>().sqrt();
        for (q, slot) in below.iter_mut().enumerate() {
            *slot += (r < (q as f64 + 1.0) / 4.0) as usize;
        }
    }
    for (q, count) in below.iter().enumerate() {
        let expect = ((q as f64 + 1.0) / 4.0).powi(3);
        assert!((*count as f64 / n as f64 - expect).abs() < 0.01, "P(r < {}) = {count}/{n}", (q + 1) as f64 / 4.0);
    }
}

#[test]
fn rewards_agree_with_the_relabelled_goals() {
    for task in replay::task::TASKS {
        let t = table(task, 20);
        let drawn = draw(&t, 2000, 7);
        let batch = build_batch(task, &SamplerConfig::default(), &drawn, &mut SmallRng::seed_from_u64(8));
        let b = batch.size as usize;
        let mut successes = 0;
        for row in 0..batch.goal_copies as usize * b {
            let i = row % b;
            let r = reward(task, &batch.next_achieved_goals[i * 3..i * 3 + 3], &batch.goals[row * 3..row * 3 + 3]);
            assert_eq!(batch.rewards[row], r, "{} row {row}", task.env_id);
            successes += (r == 0.0) as usize;
        }
        assert!(successes > 0, "{}: HER should make some successes", task.env_id);
    }
}

#[test]
fn slide_jitters_in_the_plane_and_clips_to_the_table() {
    let task = task::find("FetchSlide-v4").unwrap();
    let GoalAugment::Planar { x, y } = task.goal_augment else { panic!("Slide is planar") };
    let t = table(task, 20);
    let drawn = draw(&t, 5000, 9);
    let batch = build_batch(task, &SamplerConfig { ger_radius: 0.5, ..Default::default() }, &drawn, &mut SmallRng::seed_from_u64(10));
    let b = 5000;
    let mut clipped = 0;
    for row in b..5 * b {
        let (g, base) = (&batch.goals[row * 3..row * 3 + 3], &batch.goals[(row % b) * 3..(row % b) * 3 + 3]);
        assert_eq!(g[2], base[2], "z is never jittered");
        assert!((x.0..=x.1).contains(&g[0]) && (y.0..=y.1).contains(&g[1]), "{g:?}");
        clipped += (g[0] == x.0 || g[0] == x.1 || g[1] == y.0 || g[1] == y.1) as usize;
    }
    assert!(clipped > 0, "a 0.5 m radius must reach the clip box");
}

#[test]
fn reach_has_no_ger() {
    let task = task::find("FetchReach-v4").unwrap();
    let t = table(task, 5);
    let batch = build_batch(task, &SamplerConfig::default(), &draw(&t, 256, 11), &mut SmallRng::seed_from_u64(12));
    assert_eq!((batch.goal_copies, batch.goals.len(), batch.obs_dim), (1, 256 * 3, 10));
}

#[test]
fn seeded_batches_are_reproducible() {
    let task = task::find("FetchPush-v4").unwrap();
    let t = table(task, 10);
    let make = |seed| build_batch(task, &SamplerConfig::default(), &draw(&t, 256, seed), &mut SmallRng::seed_from_u64(seed));
    assert_eq!(make(13), make(13));
    assert_ne!(make(13).goals, make(14).goals);
}

#[test]
fn draws_are_uniform_over_transitions_not_episodes() {
    let task = task::find("FetchPush-v4").unwrap();
    let table = Table::new(1_000_000, Arc::new(AtomicU64::new(1)));
    let mut rng = SmallRng::seed_from_u64(15);
    for steps in [10, 90] {
        table.insert(validate(synthetic::episode(task, steps, &mut rng), 1000).unwrap().data, vec![]);
    }
    let drawn = table.draw(20_000, &mut rng).unwrap();
    let long = drawn.iter().filter(|(e, _)| e.data.steps() == 90).count() as f64 / 20_000.0;
    assert!((long - 0.9).abs() < 0.01, "{long}");
}
