//! Properties of the KER maths on Fetch-shaped episodes of every task.

use rand::SeedableRng;
use rand::rngs::SmallRng;
use replay::episode::{EpisodeData, validate};
use replay::kaleidoscope::{KerConfig, TrajectoriesError, augment, leaves_workspace};
use replay::reflection::{Isometry, Transform, det, euler_to_mat, mat_mul, mat_to_euler};
use replay::sampler::reward;
use replay::synthetic;
use replay::task::{SlotKind, Symmetry, Task, TaskTable};

/// The task's KER symmetry (every built-in task has one).
fn sym(task: &Task) -> &Symmetry {
    task.ker.as_ref().expect("a built-in task")
}

fn episode(task: &Task, seed: u64) -> EpisodeData {
    let mut rng = SmallRng::seed_from_u64(seed);
    validate(
        synthetic::episode(task, 50, &mut rng),
        TaskTable::builtin(),
        1000,
    )
    .unwrap()
    .data
}

fn close(a: &[f32], b: &[f32], tol: f32) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol)
}

/// Euler angles are only defined up to 2π; compare the rotations instead.
fn same_rotation(a: &[f32], b: &[f32]) -> bool {
    let m = |e: &[f32]| euler_to_mat([e[0] as f64, e[1] as f64, e[2] as f64]);
    let (ma, mb) = (m(a), m(b));
    (0..3).all(|i| (0..3).all(|j| (ma[i][j] - mb[i][j]).abs() < 1e-5))
}

fn assert_same_episode(task: &Task, a: &EpisodeData, b: &EpisodeData) {
    assert!(close(&a.achieved_goals, &b.achieved_goals, 1e-5));
    assert!(close(&a.desired_goal, &b.desired_goal, 1e-5));
    assert!(close(&a.actions, &b.actions, 1e-5));
    for (ra, rb) in a
        .observations
        .chunks(task.obs_dim)
        .zip(b.observations.chunks(task.obs_dim))
    {
        for slot in &sym(task).layout {
            let r = slot.start..slot.start + slot.width();
            if slot.kind == SlotKind::Orientation {
                assert!(
                    same_rotation(&ra[r.clone()], &rb[r]),
                    "{}: orientation",
                    task.env_id
                );
            } else {
                assert!(
                    close(&ra[r.clone()], &rb[r.clone()], 1e-5),
                    "{}: slot {slot:?}",
                    task.env_id
                );
            }
        }
    }
}

#[test]
fn every_reflection_is_an_involution() {
    for task in TaskTable::builtin().iter() {
        let ep = episode(task, 1);
        for theta in [0.0, 0.05, sym(task).theta_max, -0.3] {
            let s = Isometry::new(Transform::Reflection(theta), sym(task));
            let once = s.episode(sym(task), &ep);
            assert_ne!(
                once.observations, ep.observations,
                "{}: θ={theta} changed nothing",
                task.env_id
            );
            assert_same_episode(task, &s.episode(sym(task), &once), &ep);
        }
    }
}

#[test]
fn rotations_are_undone_by_the_opposite_rotation() {
    for task in TaskTable::builtin().iter() {
        let ep = episode(task, 2);
        let there = Isometry::new(Transform::Rotation(0.2), sym(task)).episode(sym(task), &ep);
        let back = Isometry::new(Transform::Rotation(-0.2), sym(task)).episode(sym(task), &there);
        assert_same_episode(task, &back, &ep);
    }
}

#[test]
fn points_keep_their_distance_to_the_plane_on_the_other_side() {
    let task = TaskTable::builtin().find("FetchPush-v4").unwrap();
    let theta: f64 = 0.12;
    let normal = [-theta.sin(), theta.cos(), 0.0];
    let signed = |p: [f64; 3]| {
        (0..3)
            .map(|k| (p[k] - sym(task).pivot[k]) * normal[k])
            .sum::<f64>()
    };
    let s = Isometry::new(Transform::Reflection(theta), sym(task));
    for p in [[1.3, 0.9, 0.42], [1.1, 0.5, 0.6], [0.695, 0.75, 0.1]] {
        let q = s.point(p);
        assert!((signed(q) + signed(p)).abs() < 1e-12, "{p:?} -> {q:?}");
        assert!((q[2] - p[2]).abs() < 1e-12, "heights are kept");
        let mid = [0, 1, 2].map(|k| (p[k] + q[k]) / 2.0);
        assert!(signed(mid).abs() < 1e-12, "the midpoint lies on the plane");
    }
}

#[test]
fn the_zero_mirror_maps_y_to_one_and_a_half_minus_y() {
    for task in TaskTable::builtin().iter() {
        let s = Isometry::new(Transform::Reflection(0.0), sym(task));
        let q = s.point([1.3, 0.62, 0.42]);
        assert!(
            (q[0] - 1.3).abs() < 1e-12
                && (q[1] - 0.88).abs() < 1e-12
                && (q[2] - 0.42).abs() < 1e-12
        );
    }
}

#[test]
fn a_reflected_goal_is_achieved_exactly_when_the_original_was() {
    let mut agreed_successes = 0;
    for task in TaskTable::builtin().iter() {
        for seed in 0..20 {
            let ep = episode(task, seed);
            let copy = Isometry::new(Transform::Reflection(0.1), sym(task)).episode(sym(task), &ep);
            for t in 0..=ep.steps() {
                let r = reward(task, ep.achieved_goal(t), &ep.desired_goal);
                assert_eq!(
                    r,
                    reward(task, copy.achieved_goal(t), &copy.desired_goal),
                    "{} t={t}",
                    task.env_id
                );
                agreed_successes += (r == 0.0) as usize;
            }
        }
    }
    assert!(
        agreed_successes > 0,
        "the episodes should include some successes"
    );
}

#[test]
fn orientations_go_through_rotation_matrices_and_stay_proper() {
    let task = TaskTable::builtin().find("FetchPickAndPlace-v4").unwrap();
    // A cube flat on the table with yaw ψ reflected at θ has yaw 2θ − ψ.
    let (theta, psi) = (0.1, 0.7);
    let s = Isometry::new(Transform::Reflection(theta), sym(task));
    let e = s.orientation([0.0, 0.0, psi]);
    assert!(
        e[0].abs() < 1e-12 && e[1].abs() < 1e-12 && (e[2] - (2.0 * theta - psi)).abs() < 1e-12,
        "{e:?}"
    );
    // A tilted cube: the new orientation is S·R·M, a proper rotation.
    let tilted = [0.4, -0.3, 1.1];
    let out = euler_to_mat(s.orientation(tilted));
    let expect = mat_mul(
        &mat_mul(
            &Transform::Reflection(theta).matrix(),
            &euler_to_mat(tilted),
        ),
        &[[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]],
    );
    assert!((det(&expect) - 1.0).abs() < 1e-12);
    for i in 0..3 {
        for j in 0..3 {
            assert!((out[i][j] - expect[i][j]).abs() < 1e-9);
        }
    }
}

#[test]
fn euler_convention_matches_gymnasium_robotics() {
    // rotations.euler2mat([-1.2, 0.7, -2.5]) from gymnasium-robotics 1.4.2.
    let expect = [
        [-0.61274844, 0.45773674, 0.64421769],
        [0.2641745, -0.64964486, 0.71286281],
        [0.74481621, 0.60699146, 0.2771465],
    ];
    let m = euler_to_mat([-1.2, 0.7, -2.5]);
    for i in 0..3 {
        for j in 0..3 {
            assert!((m[i][j] - expect[i][j]).abs() < 1e-7);
        }
    }
    let e = mat_to_euler(&m);
    assert!((e[0] + 1.2).abs() < 1e-9 && (e[1] - 0.7).abs() < 1e-9 && (e[2] + 2.5).abs() < 1e-9);
}

#[test]
fn spin_flips_under_a_mirror_and_fingers_swap() {
    let task = TaskTable::builtin().find("FetchPush-v4").unwrap();
    let mut row = vec![0f32; 25];
    row[17..20].copy_from_slice(&[0.0, 0.0, 0.3]);
    row[9] = 0.01;
    row[10] = 0.02;
    let mut out = vec![0f32; 25];
    Isometry::new(Transform::Reflection(0.1), sym(task)).observation(sym(task), &row, &mut out);
    assert!(
        (out[19] + 0.3).abs() < 1e-7,
        "a mirrored spin turns the other way: {out:?}"
    );
    assert_eq!((out[9], out[10]), (0.02, 0.01));
    Isometry::new(Transform::Rotation(0.1), sym(task)).observation(sym(task), &row, &mut out);
    assert!((out[19] - 0.3).abs() < 1e-7, "a rotation keeps the spin");
    assert_eq!((out[9], out[10]), (0.01, 0.02));
}

/// Every KER copy of an episode whose two fingers differ: the reflections (mirrors) swap the
/// left and right finger joints and their velocities, the rotations keep them in place.
#[test]
fn ker_copies_swap_the_fingers_exactly_when_they_mirror() {
    for task in TaskTable::builtin().iter() {
        let ep = episode(task, 9);
        let d = task.obs_dim;
        let fingers: Vec<usize> = sym(task)
            .layout
            .iter()
            .filter(|s| s.kind == SlotKind::FingerPair)
            .map(|s| s.start)
            .collect();
        assert_eq!(fingers.len(), 2, "{}: joints and velocities", task.env_id);
        for row in ep.observations.chunks_exact(d) {
            for &s in &fingers {
                assert_ne!(
                    row[s],
                    row[s + 1],
                    "{}: the test needs unequal fingers",
                    task.env_id
                );
            }
        }
        let all = KerConfig {
            workspace_check: false,
            ..KerConfig::default()
        };
        let copies = augment(
            task.ker.as_ref(),
            &all,
            &ep,
            &mut SmallRng::seed_from_u64(10),
        )
        .copies;
        assert_eq!(copies.len(), 15);
        assert_eq!(copies.iter().filter(|c| c.transform.is_mirror()).count(), 8);
        for copy in &copies {
            let mirror = copy.transform.is_mirror();
            for (t, (row, out)) in ep
                .observations
                .chunks_exact(d)
                .zip(copy.data.observations.chunks_exact(d))
                .enumerate()
            {
                for &s in &fingers {
                    let expect = if mirror {
                        [row[s + 1], row[s]]
                    } else {
                        [row[s], row[s + 1]]
                    };
                    assert_eq!(
                        out[s..s + 2],
                        expect,
                        "{}: {:?}, step {t}, fingers at {s}",
                        task.env_id,
                        copy.transform
                    );
                }
            }
        }
    }
}

#[test]
fn the_gripper_command_is_unchanged_and_the_displacement_is_reflected() {
    let task = TaskTable::builtin().find("FetchSlide-v4").unwrap();
    let mut ep = episode(task, 3);
    ep.actions[..4].copy_from_slice(&[0.5, 0.2, -0.1, 0.9]);
    let copy = Isometry::new(Transform::Reflection(0.0), sym(task)).episode(sym(task), &ep);
    assert_eq!(&copy.actions[..4], &[0.5, -0.2, -0.1, 0.9]);
}

#[test]
fn default_ker_makes_sixteen_trajectories_with_mirrors() {
    let task = TaskTable::builtin().find("FetchPush-v4").unwrap();
    let config = KerConfig::default();
    assert_eq!(config.trajectories(), 16);
    let transforms = config.draw(sym(task), &mut SmallRng::seed_from_u64(4));
    assert_eq!(transforms.len(), 15);
    let reflections: Vec<f64> = transforms
        .iter()
        .filter_map(|t| match t {
            Transform::Reflection(a) => Some(*a),
            _ => None,
        })
        .collect();
    assert_eq!(reflections.len(), 8, "7 random planes and the θ=0 mirror");
    assert!(
        reflections
            .iter()
            .all(|a| (0.0..=sym(task).theta_max).contains(a))
    );
    assert!(reflections.contains(&0.0));
    assert_eq!(
        transforms
            .iter()
            .filter(|t| matches!(t, Transform::Rotation(_)))
            .count(),
        7
    );
    let plain = KerConfig {
        reflections: 3,
        mirror: false,
        workspace_check: true,
    };
    assert_eq!(
        plain.draw(sym(task), &mut SmallRng::seed_from_u64(4)).len(),
        3
    );
    assert_eq!(plain.trajectories(), 4);
}

#[test]
fn copies_that_leave_the_table_are_refused_and_counted() {
    let task = TaskTable::builtin().find("FetchPush-v4").unwrap();
    let mut ep = episode(task, 5);
    // Put the object and goal at the table's far corner, 0.02 m inside its edges.
    for t in 0..=ep.steps() {
        ep.achieved_goals[t * 3] = 1.53;
        ep.achieved_goals[t * 3 + 1] = 1.08;
    }
    let rotated = Isometry::new(Transform::Reflection(sym(task).theta_max), sym(task))
        .episode(sym(task), &ep);
    assert!(leaves_workspace(sym(task), &ep, &rotated));
    let mirrored = Isometry::new(Transform::Reflection(0.0), sym(task)).episode(sym(task), &ep);
    assert!(
        !leaves_workspace(sym(task), &ep, &mirrored),
        "the table is symmetric about y = 0.75"
    );

    let out = augment(
        task.ker.as_ref(),
        &KerConfig::default(),
        &ep,
        &mut SmallRng::seed_from_u64(6),
    );
    assert!(out.rejected > 0);
    assert_eq!(out.rejected + out.copies.len(), 15);
    for c in &out.copies {
        assert!(!leaves_workspace(sym(task), &ep, &c.data));
    }
    let unchecked = KerConfig {
        workspace_check: false,
        ..KerConfig::default()
    };
    assert_eq!(
        augment(
            task.ker.as_ref(),
            &unchecked,
            &ep,
            &mut SmallRng::seed_from_u64(6)
        )
        .copies
        .len(),
        15
    );
}

#[test]
fn a_central_episode_keeps_all_its_copies() {
    let task = TaskTable::builtin().find("FetchPush-v4").unwrap();
    let mut ep = episode(task, 7);
    for t in 0..=ep.steps() {
        ep.achieved_goals[t * 3] = 1.3;
        ep.achieved_goals[t * 3 + 1] = 0.75;
    }
    ep.desired_goal = vec![1.3, 0.75, 0.42];
    let out = augment(
        task.ker.as_ref(),
        &KerConfig::default(),
        &ep,
        &mut SmallRng::seed_from_u64(8),
    );
    assert_eq!((out.rejected, out.copies.len()), (0, 15));
}

#[test]
fn a_count_of_trajectories_gives_the_set_that_stores_that_many() {
    let authors = KerConfig::with_trajectories(16, true, true).unwrap();
    assert_eq!(authors, KerConfig::default());
    for n in 1..=33 {
        let plain = KerConfig::with_trajectories(n, false, true).unwrap();
        assert_eq!(
            (plain.trajectories(), plain.mirror),
            (n, false),
            "{n} without mirror"
        );
        assert_eq!(plain.reflections, n - 1);
        match KerConfig::with_trajectories(n, true, false) {
            Ok(mirrored) => {
                assert!(n == 1 || n % 2 == 0, "{n}");
                assert_eq!(mirrored.trajectories(), n, "{n} with mirror");
                assert_eq!((mirrored.mirror, mirrored.workspace_check), (n > 1, false));
            }
            Err(e) => {
                assert_eq!(e, TrajectoriesError::OddWithMirror(n));
                let message = e.to_string();
                assert!(
                    message.contains(&format!("--ker-trajectories {n} with --ker-mirror true"))
                );
                assert!(message.contains(&format!("give {}", n + 1)), "{message}");
            }
        }
    }
    assert_eq!(
        KerConfig::with_trajectories(0, false, true),
        Err(TrajectoriesError::Zero)
    );
}
