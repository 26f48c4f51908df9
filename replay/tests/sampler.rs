//! HER + GER statistics of the sampler on stored synthetic episodes, and KER at sample time.

use std::collections::HashMap;

use ker_proto::floats::{from_bytes, to_bytes};
use ker_proto::v1 as pb;
use rand::SeedableRng;
use rand::rngs::SmallRng;
use replay::episode::{EpisodeData, validate};
use replay::kaleidoscope::KerConfig;
use replay::reflection::{Isometry, Transform};
use replay::sampler::{SamplerConfig, ball_offset, build_batch, reward};
use replay::synthetic;
use replay::table::Table;
use replay::task::{GoalAugment, Task, TaskTable};

/// A table of episodes of `task` with the given lengths, nothing augmented.
fn table_of(task: &Task, lengths: &[usize]) -> Table {
    let table = Table::new(1_000_000, task, 1000, Default::default());
    let mut rng = SmallRng::seed_from_u64(11);
    for &steps in lengths {
        table.insert(
            validate(
                synthetic::episode(task, steps, &mut rng),
                TaskTable::builtin(),
                1000,
            )
            .unwrap()
            .data,
            vec![],
        );
    }
    table
}

fn table(task: &Task, n: usize) -> Table {
    table_of(task, &vec![50; n])
}

/// A table of `n` 50-step episodes whose achieved goal differs at every step, so that a
/// HER goal names the one step it was taken from.
fn carried_table(task: &Task, n: usize) -> Table {
    let table = Table::new(1_000_000, task, 1000, Default::default());
    let mut rng = SmallRng::seed_from_u64(12);
    for _ in 0..n {
        let ep = synthetic::carried_episode(task, 50, &mut rng);
        table.insert(
            validate(ep, TaskTable::builtin(), 1000).unwrap().data,
            vec![],
        );
    }
    table
}

fn sample(task: &Task, config: &SamplerConfig, table: &Table, n: usize, seed: u64) -> pb::Batch {
    build_batch(task, config, table, n, &mut SmallRng::seed_from_u64(seed)).unwrap()
}

fn floats(b: &[u8]) -> Vec<f32> {
    from_bytes("test", b).unwrap()
}

fn stored(table: &Table) -> HashMap<u64, EpisodeData> {
    table
        .read(0, usize::MAX, false)
        .into_iter()
        .map(|(m, d)| (m.id, d))
        .collect()
}

#[test]
fn her_relabels_the_configured_fraction_with_future_achieved_goals() {
    let task = TaskTable::builtin().find("FetchPush-v4").unwrap();
    let t = table(task, 40);
    let episodes = stored(&t);
    let config = SamplerConfig::default();
    let batch = sample(task, &config, &t, 20_000, 1);
    let relabelled = batch.her_relabelled.iter().filter(|&&r| r).count() as f64 / 20_000.0;
    assert!((relabelled - 0.8).abs() < 0.015, "{relabelled}");
    let (goals, obs, actions) = (
        floats(&batch.goals),
        floats(&batch.observations),
        floats(&batch.actions),
    );
    for i in 0..20_000 {
        let ep = &episodes[&batch.episode_ids[i]];
        let step = batch.steps[i] as usize;
        assert_eq!(
            &obs[i * 25..(i + 1) * 25],
            &ep.observations[step * 25..(step + 1) * 25]
        );
        assert_eq!(
            &actions[i * 4..(i + 1) * 4],
            &ep.actions[step * 4..(step + 1) * 4]
        );
        let goal = &goals[i * 3..i * 3 + 3];
        if batch.her_relabelled[i] {
            let found = (step + 1..=ep.steps()).any(|f| ep.achieved_goal(f) == goal);
            assert!(
                found,
                "goal {goal:?} is not an achieved goal after step {step}"
            );
        } else {
            assert_eq!(goal, &ep.desired_goal);
        }
    }
    let none = sample(
        task,
        &SamplerConfig {
            future_p: 0.0,
            ..config
        },
        &t,
        1000,
        3,
    );
    assert!(none.her_relabelled.iter().all(|r| !r));
}

/// HER "future" (`docs/DESIGN.md` §4): the goal of the transition t → t+1 of an episode
/// of T steps is the achieved goal of a step t' uniform in t+1 ..= T, the achieved goal
/// after the transition or a later one; never that of step t or before.
#[test]
fn her_goals_come_from_a_step_uniform_in_t_plus_one_to_the_end() {
    for task in TaskTable::builtin().iter() {
        let t = carried_table(task, 40);
        let episodes = stored(&t);
        for ep in episodes.values() {
            for a in 0..ep.steps() {
                for b in a + 1..=ep.steps() {
                    assert_ne!(
                        ep.achieved_goal(a),
                        ep.achieved_goal(b),
                        "{}: the test needs a new achieved goal at every step",
                        task.env_id
                    );
                }
            }
        }
        let batch = sample(task, &SamplerConfig::default(), &t, 20_000, 21);
        let goals = floats(&batch.goals);
        let (mut relabelled, mut at_next, mut at_end) = (0usize, 0usize, 0usize);
        let (mut expect_at_each_end, mut position) = (0.0f64, 0.0f64);
        for i in 0..batch.size as usize {
            let ep = &episodes[&batch.episode_ids[i]];
            let (step, end) = (batch.steps[i] as usize, ep.steps());
            let goal = &goals[i * 3..i * 3 + 3];
            if !batch.her_relabelled[i] {
                assert_eq!(goal, &ep.desired_goal);
                continue;
            }
            let from: Vec<usize> = (0..=end).filter(|&f| ep.achieved_goal(f) == goal).collect();
            assert_eq!(
                from.len(),
                1,
                "{}: goal {goal:?} is no achieved goal of its episode",
                task.env_id
            );
            let f = from[0];
            assert!(
                (step + 1..=end).contains(&f),
                "{}: the transition from step {step} got the achieved goal of step {f}, \
                 outside {}..={end}",
                task.env_id,
                step + 1
            );
            // Uniform over the k = T − t candidates: each end has probability 1/k, and
            // (t' − t − ½)/k averages ½.
            let k = (end - step) as f64;
            relabelled += 1;
            at_next += (f == step + 1) as usize;
            at_end += (f == end) as usize;
            expect_at_each_end += 1.0 / k;
            position += ((f - step) as f64 - 0.5) / k;
        }
        let spread = 4.0 * expect_at_each_end.sqrt();
        for (name, count) in [("t+1", at_next), ("T", at_end)] {
            assert!(
                (count as f64 - expect_at_each_end).abs() < spread,
                "{}: {count} goals from step {name}, expected {expect_at_each_end:.0}",
                task.env_id
            );
        }
        let position = position / relabelled as f64;
        assert!(
            (position - 0.5).abs() < 0.01,
            "{}: mean position {position} in t+1..=T",
            task.env_id
        );
    }
}

#[test]
fn ger_offsets_fill_the_success_ball_uniformly() {
    let task = TaskTable::builtin().find("FetchPickAndPlace-v4").unwrap();
    let t = table(task, 40);
    let batch = sample(task, &SamplerConfig::default(), &t, 10_000, 4);
    assert_eq!(batch.goal_copies, 5);
    let goals = floats(&batch.goals);
    assert_eq!(goals.len(), 5 * 10_000 * 3);
    let b = 10_000;
    let mut inner = 0usize;
    let mut mean = [0.0f64; 3];
    let mut n = 0usize;
    for c in 1..5 {
        for i in 0..b {
            let base = &goals[i * 3..i * 3 + 3];
            let g = &goals[(c * b + i) * 3..(c * b + i) * 3 + 3];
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
        assert!(
            (m / n as f64).abs() < 0.001,
            "offsets are centred: {mean:?}"
        );
    }
}

#[test]
fn ball_offset_radius_follows_the_cube_root_law() {
    let mut rng = SmallRng::seed_from_u64(6);
    let n = 50_000;
    let mut below = [0usize; 4];
    let mut v = [0.0; 3];
    for _ in 0..n {
        ball_offset(1.0, &mut v, &mut rng);
        let r = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        for (q, slot) in below.iter_mut().enumerate() {
            *slot += (r < (q as f64 + 1.0) / 4.0) as usize;
        }
    }
    for (q, count) in below.iter().enumerate() {
        let expect = ((q as f64 + 1.0) / 4.0).powi(3);
        assert!(
            (*count as f64 / n as f64 - expect).abs() < 0.01,
            "P(r < {}) = {count}/{n}",
            (q + 1) as f64 / 4.0
        );
    }
}

#[test]
fn rewards_agree_with_the_relabelled_goals() {
    for task in replay::task::TaskTable::builtin().iter() {
        let t = table(task, 20);
        let batch = sample(task, &SamplerConfig::default(), &t, 2000, 7);
        let (next_ag, goals, rewards) = (
            floats(&batch.next_achieved_goals),
            floats(&batch.goals),
            floats(&batch.rewards),
        );
        let b = batch.size as usize;
        assert_eq!(rewards.len(), batch.goal_copies as usize * b);
        let mut successes = 0;
        for row in 0..batch.goal_copies as usize * b {
            let i = row % b;
            let r = reward(
                task,
                &next_ag[i * 3..i * 3 + 3],
                &goals[row * 3..row * 3 + 3],
            );
            assert_eq!(rewards[row], r, "{} row {row}", task.env_id);
            successes += (r == 0.0) as usize;
        }
        assert!(
            successes > 0,
            "{}: HER should make some successes",
            task.env_id
        );
    }
}

#[test]
fn slide_jitters_in_the_plane_and_clips_to_the_table() {
    let task = TaskTable::builtin().find("FetchSlide-v4").unwrap();
    let GoalAugment::Planar { x, y } = task.goal_augment else {
        panic!("Slide is planar")
    };
    let t = table(task, 20);
    let batch = sample(
        task,
        &SamplerConfig {
            ger_radius: Some(0.5),
            ..Default::default()
        },
        &t,
        5000,
        9,
    );
    let goals = floats(&batch.goals);
    let b = 5000;
    let mut clipped = 0;
    for row in b..5 * b {
        let (g, base) = (
            &goals[row * 3..row * 3 + 3],
            &goals[(row % b) * 3..(row % b) * 3 + 3],
        );
        assert_eq!(g[2], base[2], "z is never jittered");
        assert!(
            (x.0..=x.1).contains(&g[0]) && (y.0..=y.1).contains(&g[1]),
            "{g:?}"
        );
        clipped += (g[0] == x.0 || g[0] == x.1 || g[1] == y.0 || g[1] == y.1) as usize;
    }
    assert!(clipped > 0, "a 0.5 m radius must reach the clip box");
}

#[test]
fn reach_has_no_ger() {
    let task = TaskTable::builtin().find("FetchReach-v4").unwrap();
    let t = table(task, 5);
    let batch = sample(task, &SamplerConfig::default(), &t, 256, 11);
    assert_eq!(
        (batch.goal_copies, batch.goals.len(), batch.obs_dim),
        (1, 256 * 3 * 4, 10)
    );
}

#[test]
fn seeded_batches_are_reproducible() {
    let task = TaskTable::builtin().find("FetchPush-v4").unwrap();
    let t = table(task, 10);
    let make = |seed| sample(task, &SamplerConfig::default(), &t, 256, seed);
    assert_eq!(make(13), make(13));
    assert_ne!(make(13).goals, make(14).goals);
}

#[test]
fn draws_are_uniform_over_transitions_not_episodes() {
    let task = TaskTable::builtin().find("FetchPush-v4").unwrap();
    let t = table_of(task, &[10, 90]);
    let batch = sample(task, &SamplerConfig::default(), &t, 20_000, 15);
    let long_id = t.read(0, 2, false)[1].0.id;
    let long = batch
        .episode_ids
        .iter()
        .filter(|&&id| id == long_id)
        .count() as f64
        / 20_000.0;
    assert!((long - 0.9).abs() < 0.01, "{long}");
}

#[test]
fn an_empty_table_gives_no_batch() {
    let task = TaskTable::builtin().find("FetchPush-v4").unwrap();
    assert!(
        build_batch(
            task,
            &SamplerConfig::default(),
            &table(task, 0),
            1,
            &mut SmallRng::seed_from_u64(16)
        )
        .is_none()
    );
}

/// KER at sample time with this set; no HER (every goal is the episode's own) and no GER,
/// so that each row can be compared with its stored transition moved by a known transform.
fn ker_at_sample(ker: KerConfig) -> SamplerConfig {
    SamplerConfig {
        ker: Some(ker),
        future_p: 0.0,
        ger_copies: 0,
        ..SamplerConfig::default()
    }
}

/// Row `i` of `batch`: observation, next observation, achieved goal, next achieved goal,
/// action and goal, in that order.
fn row(task: &Task, batch: &pb::Batch, i: usize) -> [Vec<f32>; 6] {
    let (d, g, a) = (task.obs_dim, task.goal_dim, task.action_dim);
    let part = |bytes: &[u8], w: usize| floats(bytes)[i * w..(i + 1) * w].to_vec();
    [
        part(&batch.observations, d),
        part(&batch.next_observations, d),
        part(&batch.achieved_goals, g),
        part(&batch.next_achieved_goals, g),
        part(&batch.actions, a),
        part(&batch.goals, g),
    ]
}

/// Row `i`'s stored transition (its episode's own goal), cut from its whole episode moved
/// by `transform` (`Isometry::episode`, which the reference tests hold to the numpy code).
fn stored_row_moved(
    task: &Task,
    batch: &pb::Batch,
    episodes: &HashMap<u64, EpisodeData>,
    i: usize,
    transform: Transform,
) -> [Vec<f32>; 6] {
    let (d, g, a) = (task.obs_dim, task.goal_dim, task.action_dim);
    let symmetry = task.ker.as_ref().unwrap();
    let ep = Isometry::new(transform, symmetry).episode(symmetry, &episodes[&batch.episode_ids[i]]);
    let t = batch.steps[i] as usize;
    [
        ep.observations[t * d..(t + 1) * d].to_vec(),
        ep.observations[(t + 1) * d..(t + 2) * d].to_vec(),
        ep.achieved_goals[t * g..(t + 1) * g].to_vec(),
        ep.achieved_goals[(t + 1) * g..(t + 2) * g].to_vec(),
        ep.actions[t * a..(t + 1) * a].to_vec(),
        ep.desired_goal.clone(),
    ]
}

#[test]
fn ker_at_sample_moves_each_transition_whole_by_the_mirror_or_not_at_all() {
    let task = TaskTable::builtin().find("FetchPush-v4").unwrap();
    let t = table(task, 20);
    let episodes = stored(&t);
    let ker = KerConfig {
        reflections: 0,
        mirror: true,
        workspace_check: false,
    };
    let n = 4000;
    let batch = sample(task, &ker_at_sample(ker), &t, n, 21);
    let mirror = Transform::Identity.mirrored();
    let mut mirrored = 0;
    for i in 0..n {
        let got = row(task, &batch, i);
        if got == stored_row_moved(task, &batch, &episodes, i, mirror) {
            mirrored += 1;
        } else {
            let real = stored_row_moved(task, &batch, &episodes, i, Transform::Identity);
            assert_eq!(
                got, real,
                "row {i} is neither its transition nor its mirror"
            );
        }
    }
    let share = mirrored as f64 / n as f64;
    assert!((share - 0.5).abs() < 0.03, "{share}");
    // Rewards are the moved goals' (distances are kept, so the real ones).
    let (g, rewards) = (task.goal_dim, floats(&batch.rewards));
    let (next_ag, goals) = (floats(&batch.next_achieved_goals), floats(&batch.goals));
    let rows = next_ag.chunks_exact(g).zip(goals.chunks_exact(g));
    for (r, (achieved, goal)) in rewards.iter().zip(rows) {
        assert_eq!(*r, reward(task, achieved, goal));
    }
}

/// A table of `n` synthetic episodes whose goal points (achieved and desired) are moved
/// near a corner of the workspace, where a rotation about the pivot can take them off it.
fn cornered_table(task: &Task, n: usize) -> Table {
    let workspace = task.ker.as_ref().unwrap().workspace;
    let corner = [workspace.x.1 as f32 - 0.02, workspace.y.1 as f32 - 0.02];
    let table = Table::new(1_000_000, task, 1000, Default::default());
    let mut rng = SmallRng::seed_from_u64(25);
    for _ in 0..n {
        let mut ep = synthetic::episode(task, 50, &mut rng);
        let mut goals = floats(&ep.achieved_goals);
        let mut desired = floats(&ep.desired_goal);
        let shift = [corner[0] - goals[0], corner[1] - goals[1]];
        for p in goals.chunks_exact_mut(3).chain([&mut desired[..]]) {
            p[0] += shift[0];
            p[1] += shift[1];
        }
        ep.achieved_goals = to_bytes(goals);
        ep.desired_goal = to_bytes(desired);
        table.insert(
            validate(ep, TaskTable::builtin(), 1000).unwrap().data,
            vec![],
        );
    }
    table
}

#[test]
fn ker_at_sample_keeps_the_real_transition_once_in_as_many_as_insert_stores() {
    let task = TaskTable::builtin().find("FetchPush-v4").unwrap();
    let symmetry = task.ker.as_ref().unwrap();
    let t = cornered_table(task, 20);
    let episodes = stored(&t);
    let n = 16_000;
    let unchecked = KerConfig {
        workspace_check: false,
        ..KerConfig::default()
    };
    let batch = sample(task, &ker_at_sample(unchecked), &t, n, 22);
    let mut real = 0;
    let mut left_the_table = 0;
    let inside = |p: &[f32]| symmetry.workspace.contains(p[0] as f64, p[1] as f64);
    for i in 0..n {
        let got = row(task, &batch, i);
        let was = stored_row_moved(task, &batch, &episodes, i, Transform::Identity);
        real += (got == was) as usize;
        left_the_table += (inside(&was[2]) && !inside(&got[2])) as usize;
        // Vertical planes through the pivot: heights and horizontal distances to it stay.
        let (ag, ag0) = (&got[2], &was[2]);
        assert_eq!(ag[2], ag0[2], "row {i}: the object's height changed");
        let r =
            |p: &[f32]| (p[0] as f64 - symmetry.pivot[0]).hypot(p[1] as f64 - symmetry.pivot[1]);
        assert!(
            (r(ag) - r(ag0)).abs() < 1e-5,
            "row {i}: {} against {}",
            r(ag),
            r(ag0)
        );
    }
    let share = real as f64 / n as f64;
    let expected = 1.0 / KerConfig::default().trajectories() as f64;
    assert!(
        (share - expected).abs() < 0.01,
        "{share} against {expected}"
    );
    // Unchecked, some moved objects leave the table: what the check is there for.
    assert!(left_the_table > 0);

    let checked = sample(task, &ker_at_sample(KerConfig::default()), &t, n, 23);
    for i in 0..n {
        let got = row(task, &checked, i);
        let was = stored_row_moved(task, &checked, &episodes, i, Transform::Identity);
        for (p, p0) in [(&got[2], &was[2]), (&got[3], &was[3]), (&got[5], &was[5])] {
            assert!(
                !inside(p0) || inside(p),
                "row {i}: {p0:?} moved off the table to {p:?}"
            );
        }
    }
}

#[test]
fn draw_one_gives_each_stored_trajectory_its_share() {
    let task = TaskTable::builtin().find("FetchPush-v4").unwrap();
    let symmetry = task.ker.as_ref().unwrap();
    let ker = KerConfig::default();
    let mut rng = SmallRng::seed_from_u64(24);
    let n = 32_000;
    let (mut identity, mut mirrors) = (0, 0);
    for _ in 0..n {
        let transform = ker.draw_one(symmetry, &mut rng);
        identity += (transform == Transform::Identity) as usize;
        mirrors += transform.is_mirror() as usize;
    }
    let trajectories = ker.trajectories() as f64;
    assert!((identity as f64 / n as f64 - 1.0 / trajectories).abs() < 0.005);
    assert!((mirrors as f64 / n as f64 - 0.5).abs() < 0.01);
}
