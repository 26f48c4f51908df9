//! The task table: every per-task constant (dimensions, observation layout, KER pivot and
//! bound, success threshold, GER mode, workspace) in one place.
//!
//! Sources: gymnasium-robotics 1.4.2 (`fetch/*.xml`, `fetch_env.py`) for layouts, tables and
//! thresholds; the ITER authors' code for pivots and θmax (see `docs/DESIGN.md` §2–§4).

/// How one slice of an observation transforms under a reflection or rotation about a
/// vertical axis (see [`crate::reflection`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SlotKind {
    /// A position in the world: transformed about the pivot.
    Point,
    /// A difference of positions or a linear velocity: transformed without the pivot.
    Vector,
    /// A world-frame angular velocity: picks up the sign of the determinant.
    Pseudovector,
    /// Euler angles of the object (gymnasium-robotics' `mat2euler` convention).
    Orientation,
    /// The two finger joints (or their velocities): swapped by a mirror.
    FingerPair,
}

/// A slice `start..start + kind's width` of the observation vector.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Slot {
    pub kind: SlotKind,
    pub start: usize,
}

impl Slot {
    const fn new(kind: SlotKind, start: usize) -> Self {
        Self { kind, start }
    }

    /// Floats the slot covers.
    pub fn width(&self) -> usize {
        match self.kind {
            SlotKind::FingerPair => 2,
            _ => 3,
        }
    }
}

/// Push, Slide and PickAndPlace: grip_pos, object_pos, object_rel_pos, gripper_state,
/// object_rot, object_velp, object_velr, grip_velp, gripper_vel.
const OBJECT_LAYOUT: &[Slot] = &[
    Slot::new(SlotKind::Point, 0),
    Slot::new(SlotKind::Point, 3),
    Slot::new(SlotKind::Vector, 6),
    Slot::new(SlotKind::FingerPair, 9),
    Slot::new(SlotKind::Orientation, 11),
    Slot::new(SlotKind::Vector, 14),
    Slot::new(SlotKind::Pseudovector, 17),
    Slot::new(SlotKind::Vector, 20),
    Slot::new(SlotKind::FingerPair, 23),
];

/// Reach: grip_pos, gripper_state, grip_velp, gripper_vel.
const REACH_LAYOUT: &[Slot] = &[
    Slot::new(SlotKind::Point, 0),
    Slot::new(SlotKind::FingerPair, 3),
    Slot::new(SlotKind::Vector, 5),
    Slot::new(SlotKind::FingerPair, 8),
];

/// How GER jitters goals for a task.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GoalAugment {
    /// No GER (FetchReach, as in the authors' code).
    None,
    /// Offsets uniform in the success ball.
    Ball,
    /// The ball's draw with z = 0, goals clipped to the table (FetchSlide).
    Planar { x: (f32, f32), y: (f32, f32) },
}

/// An axis-aligned box in the horizontal plane: the table top a KER copy must stay over.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Workspace {
    pub x: (f64, f64),
    pub y: (f64, f64),
}

impl Workspace {
    pub fn contains(&self, x: f64, y: f64) -> bool {
        (self.x.0..=self.x.1).contains(&x) && (self.y.0..=self.y.1).contains(&y)
    }
}

/// Everything the server needs to know about one environment.
#[derive(Debug, Clone, PartialEq)]
pub struct Task {
    pub env_id: &'static str,
    pub obs_dim: usize,
    pub layout: &'static [Slot],
    /// A point of every KER plane (the robot base).
    pub pivot: [f64; 3],
    /// Reflection angles are drawn from U(0, θmax).
    pub theta_max: f64,
    /// Success when ‖ag − g‖ ≤ this (the env's `distance_threshold`).
    pub distance_threshold: f32,
    pub goal_augment: GoalAugment,
    pub workspace: Workspace,
}

pub const GOAL_DIM: usize = 3;
pub const ACTION_DIM: usize = 4;

/// `table0` of push.xml, pick_and_place.xml and reach.xml: centre (1.3, 0.75), half-size
/// (0.25, 0.35).
const SMALL_TABLE: Workspace = Workspace {
    x: (1.05, 1.55),
    y: (0.40, 1.10),
};
/// `table0` of slide.xml: centre (1.3244, 0.7502), half-size (0.625, 0.45).
const SLIDE_TABLE: Workspace = Workspace {
    x: (0.6994, 1.9494),
    y: (0.3002, 1.2002),
};

const BASE_PIVOT: [f64; 3] = [0.695, 0.75, 0.0];
const BASE_THETA_MAX: f64 = 0.1443;

pub static TASKS: &[Task] = &[
    Task {
        env_id: "FetchReach-v4",
        obs_dim: 10,
        layout: REACH_LAYOUT,
        pivot: BASE_PIVOT,
        theta_max: BASE_THETA_MAX,
        distance_threshold: 0.05,
        goal_augment: GoalAugment::None,
        workspace: SMALL_TABLE,
    },
    Task {
        env_id: "FetchPush-v4",
        obs_dim: 25,
        layout: OBJECT_LAYOUT,
        pivot: BASE_PIVOT,
        theta_max: BASE_THETA_MAX,
        distance_threshold: 0.05,
        goal_augment: GoalAugment::Ball,
        workspace: SMALL_TABLE,
    },
    Task {
        env_id: "FetchPickAndPlace-v4",
        obs_dim: 25,
        layout: OBJECT_LAYOUT,
        pivot: BASE_PIVOT,
        theta_max: BASE_THETA_MAX,
        distance_threshold: 0.05,
        goal_augment: GoalAugment::Ball,
        workspace: SMALL_TABLE,
    },
    Task {
        env_id: "FetchSlide-v4",
        obs_dim: 25,
        layout: OBJECT_LAYOUT,
        pivot: [0.34, 0.75, 0.0],
        theta_max: 0.0697,
        distance_threshold: 0.05,
        goal_augment: GoalAugment::Planar {
            x: (0.695, 1.945),
            y: (0.3, 1.2),
        },
        workspace: SLIDE_TABLE,
    },
];

/// The task for an env id, if the server knows it.
pub fn find(env_id: &str) -> Option<&'static Task> {
    TASKS.iter().find(|t| t.env_id == env_id)
}

/// The known env ids, for error messages.
pub fn known_ids() -> String {
    TASKS
        .iter()
        .map(|t| t.env_id)
        .collect::<Vec<_>>()
        .join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layouts_cover_every_float_once() {
        for task in TASKS {
            let mut covered = vec![0u8; task.obs_dim];
            for slot in task.layout {
                for c in &mut covered[slot.start..slot.start + slot.width()] {
                    *c += 1;
                }
            }
            assert!(
                covered.iter().all(|&c| c == 1),
                "{}: {covered:?}",
                task.env_id
            );
        }
    }

    #[test]
    fn lookup_by_id() {
        assert_eq!(find("FetchSlide-v4").unwrap().theta_max, 0.0697);
        assert!(find("FetchPush-v3").is_none());
        assert!(known_ids().contains("FetchPickAndPlace-v4"));
    }
}
