//! The task table: every per-task constant (dimensions, success threshold, reward
//! convention, GER mode, and the KER layout, pivot, bound and workspace) in one place.
//!
//! The table is TOML: the built-in one is `replay/tasks/fetch-v4.toml`, compiled into the
//! binary, and `replay serve --tasks FILE` replaces it, so a new goal task needs an entry
//! and no code. A bad file is refused with its line and the field named. The Fetch numbers
//! come from gymnasium-robotics 1.4.2 and the ITER authors' code (`docs/DESIGN.md` §2–§4).

use std::path::Path;
use std::sync::LazyLock;

use serde::Deserialize;
use toml::Spanned;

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
    /// A quantity no vertical-plane reflection changes (a height, a joint width).
    Scalar,
}

impl SlotKind {
    /// Floats a slot of this kind covers.
    pub fn width(self) -> usize {
        match self {
            SlotKind::FingerPair => 2,
            SlotKind::Scalar => 1,
            _ => 3,
        }
    }
}

/// A slice `start..start + kind's width` of the observation vector.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Slot {
    pub kind: SlotKind,
    pub start: usize,
}

impl Slot {
    /// Floats the slot covers.
    pub fn width(&self) -> usize {
        self.kind.width()
    }
}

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

/// What the env pays per step: the learner clips its critic's targets to the range this
/// implies, and HER's relabelled rewards follow it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RewardConvention {
    /// −1 until the goal is reached, then 0 (Fetch).
    MinusOneZero,
    /// 0 until the goal is reached, then 1 (gymnasium-robotics' mazes).
    ZeroOne,
}

impl RewardConvention {
    pub fn reward(self, success: bool) -> f32 {
        match (self, success) {
            (RewardConvention::MinusOneZero, true) => 0.0,
            (RewardConvention::MinusOneZero, false) => -1.0,
            (RewardConvention::ZeroOne, true) => 1.0,
            (RewardConvention::ZeroOne, false) => 0.0,
        }
    }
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

/// A task's mirror symmetry: what KER needs to reflect its episodes.
#[derive(Debug, Clone, PartialEq)]
pub struct Symmetry {
    /// Every float of the observation, slot by slot.
    pub layout: Vec<Slot>,
    /// Starts of the 3-wide free vectors of the action (the mocap displacement); the
    /// rest of the action is unchanged.
    pub action_vectors: Vec<usize>,
    /// A point of every KER plane (the robot base).
    pub pivot: [f64; 3],
    /// Reflection angles are drawn from U(0, θmax).
    pub theta_max: f64,
    pub workspace: Workspace,
}

impl Symmetry {
    /// A checksum of what rebuilding a stored KER copy from its transform depends on: the
    /// layout, the action's vectors and the pivot (the angle bound and the workspace only
    /// choose new copies). Stored beside the copies, so that a server whose task file has
    /// moved these refuses to rebuild copies it would get wrong.
    pub fn rebuild_digest(&self) -> u32 {
        let mut bytes = Vec::with_capacity(9 * self.layout.len() + 64);
        for slot in &self.layout {
            bytes.push(match slot.kind {
                SlotKind::Point => 1,
                SlotKind::Vector => 2,
                SlotKind::Pseudovector => 3,
                SlotKind::Orientation => 4,
                SlotKind::FingerPair => 5,
                SlotKind::Scalar => 6,
            });
            bytes.extend((slot.start as u64).to_le_bytes());
        }
        bytes.push(0);
        for &start in &self.action_vectors {
            bytes.extend((start as u64).to_le_bytes());
        }
        bytes.push(0);
        for p in self.pivot {
            bytes.extend(p.to_le_bytes());
        }
        crc32c::crc32c(&bytes)
    }
}

/// Everything the server needs to know about one environment.
#[derive(Debug, Clone, PartialEq)]
pub struct Task {
    pub env_id: String,
    pub obs_dim: usize,
    pub goal_dim: usize,
    pub action_dim: usize,
    /// Success when ‖ag − g‖ ≤ this (the env's `distance_threshold`).
    pub distance_threshold: f32,
    pub reward: RewardConvention,
    pub goal_augment: GoalAugment,
    /// GER offsets are drawn from the ball of this radius.
    pub ger_radius: f64,
    /// None: the task has no symmetry, and gets HER + GER without KER.
    pub ker: Option<Symmetry>,
}

/// The widest goal a task may have (the metadata of every stored episode keeps its goal
/// inline).
pub const MAX_GOAL_DIM: usize = 16;
/// The widest observation or action a task may have: vectors of floats, not images (a
/// 50-step episode of this width already passes the default message limit).
pub const MAX_DIM: usize = 1 << 16;

/// The tasks a server knows, by env id.
#[derive(Clone, PartialEq)]
pub struct TaskTable {
    tasks: Vec<Task>,
}

/// The ids only: the server logs its configuration at start.
impl std::fmt::Debug for TaskTable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_list()
            .entries(self.tasks.iter().map(|t| &t.env_id))
            .finish()
    }
}

/// A task file that cannot be used, with where and why.
#[derive(Debug, thiserror::Error)]
pub enum TaskFileError {
    #[error("cannot read task file {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("{origin}: {message}")]
    Parse { origin: String, message: String },
    #[error("{origin}:{line}: task {env_id:?}, field `{field}`: {message}")]
    Invalid {
        origin: String,
        line: usize,
        env_id: String,
        field: &'static str,
        message: String,
    },
}

const BUILTIN_TOML: &str = include_str!("../tasks/fetch-v4.toml");
static BUILTIN: LazyLock<TaskTable> = LazyLock::new(|| {
    TaskTable::parse(BUILTIN_TOML, "replay/tasks/fetch-v4.toml").expect("the built-in table")
});

impl TaskTable {
    /// The four Fetch-v4 tasks.
    pub fn builtin() -> &'static TaskTable {
        &BUILTIN
    }

    /// The built-in table's source, for `replay tasks`.
    pub fn builtin_toml() -> &'static str {
        BUILTIN_TOML
    }

    /// Reads and checks a task file.
    pub fn load(path: &Path) -> Result<TaskTable, TaskFileError> {
        let text = std::fs::read_to_string(path).map_err(|source| TaskFileError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::parse(&text, &path.display().to_string())
    }

    /// Parses and checks a table; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> Result<TaskTable, TaskFileError> {
        let file: TaskFile = toml::from_str(text).map_err(|e| TaskFileError::Parse {
            origin: origin.to_owned(),
            message: e.to_string(),
        })?;
        let mut tasks: Vec<Task> = Vec::with_capacity(file.task.len());
        for entry in file.task {
            let line = 1 + text[..entry.span().start].matches('\n').count();
            let entry = entry.into_inner();
            let env_id = entry.env_id.clone();
            let task = entry
                .check()
                .map_err(|(field, message)| TaskFileError::Invalid {
                    origin: origin.to_owned(),
                    line,
                    env_id: env_id.clone(),
                    field,
                    message,
                })?;
            if tasks.iter().any(|t| t.env_id == task.env_id) {
                return Err(TaskFileError::Invalid {
                    origin: origin.to_owned(),
                    line,
                    env_id,
                    field: "env_id",
                    message: "a second entry for this env id".into(),
                });
            }
            tasks.push(task);
        }
        if tasks.is_empty() {
            return Err(TaskFileError::Parse {
                origin: origin.to_owned(),
                message: "no [[task]] entry".into(),
            });
        }
        Ok(TaskTable { tasks })
    }

    /// The task for an env id, if the table has it.
    pub fn find(&self, env_id: &str) -> Option<&Task> {
        self.tasks.iter().find(|t| t.env_id == env_id)
    }

    pub fn iter(&self) -> impl Iterator<Item = &Task> {
        self.tasks.iter()
    }

    /// The known env ids, for error messages.
    pub fn known_ids(&self) -> String {
        self.tasks
            .iter()
            .map(|t| t.env_id.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// Keeps the table for the rest of the process, as every table and episode refers to
    /// its task (one table per server: leaking it costs nothing).
    pub fn leak(self) -> &'static TaskTable {
        Box::leak(Box::new(self))
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct TaskFile {
    #[serde(default)]
    task: Vec<Spanned<TaskEntry>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct TaskEntry {
    env_id: String,
    obs_dim: usize,
    goal_dim: usize,
    action_dim: usize,
    distance_threshold: f64,
    reward: RewardConvention,
    ger: GerEntry,
    ker: Option<KerEntry>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields, tag = "mode", rename_all = "snake_case")]
enum GerEntry {
    None,
    Ball {
        radius: Option<f64>,
    },
    Planar {
        radius: Option<f64>,
        x: [f32; 2],
        y: [f32; 2],
    },
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct KerEntry {
    pivot: [f64; 3],
    theta_max: f64,
    workspace: WorkspaceEntry,
    #[serde(default)]
    points: Vec<usize>,
    #[serde(default)]
    vectors: Vec<usize>,
    #[serde(default)]
    pseudovectors: Vec<usize>,
    #[serde(default)]
    orientations: Vec<usize>,
    #[serde(default)]
    finger_pairs: Vec<usize>,
    #[serde(default)]
    scalars: Vec<usize>,
    #[serde(default)]
    action_vectors: Vec<usize>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct WorkspaceEntry {
    x: [f64; 2],
    y: [f64; 2],
}

type Refusal = (&'static str, String);

fn range(field: &'static str, [lo, hi]: [f64; 2]) -> Result<(f64, f64), Refusal> {
    if lo.is_finite() && hi.is_finite() && lo <= hi {
        Ok((lo, hi))
    } else {
        Err((field, format!("[{lo}, {hi}] is not a range [lo, hi]")))
    }
}

impl TaskEntry {
    fn check(self) -> Result<Task, Refusal> {
        if self.env_id.is_empty() {
            return Err(("env_id", "is empty".into()));
        }
        for (field, dim) in [
            ("obs_dim", self.obs_dim),
            ("goal_dim", self.goal_dim),
            ("action_dim", self.action_dim),
        ] {
            if dim == 0 {
                return Err((field, "must be at least 1".into()));
            }
            if dim > MAX_DIM {
                return Err((
                    field,
                    format!("{dim} is wider than the {MAX_DIM} floats allowed"),
                ));
            }
        }
        if self.goal_dim > MAX_GOAL_DIM {
            return Err((
                "goal_dim",
                format!(
                    "{} is wider than the {MAX_GOAL_DIM} floats a goal may have",
                    self.goal_dim
                ),
            ));
        }
        if !(self.distance_threshold.is_finite() && self.distance_threshold > 0.0) {
            return Err((
                "distance_threshold",
                format!("{} is not a positive distance", self.distance_threshold),
            ));
        }
        let threshold = self.distance_threshold;
        let (goal_augment, radius) = match self.ger {
            GerEntry::None => (GoalAugment::None, None),
            GerEntry::Ball { radius } => (GoalAugment::Ball, radius),
            GerEntry::Planar { radius, x, y } => {
                if self.goal_dim < 2 {
                    return Err(("ger.mode", "planar needs goal_dim of at least 2".into()));
                }
                let x = range("ger.x", x.map(f64::from))?;
                let y = range("ger.y", y.map(f64::from))?;
                let narrow = |(lo, hi): (f64, f64)| (lo as f32, hi as f32);
                (
                    GoalAugment::Planar {
                        x: narrow(x),
                        y: narrow(y),
                    },
                    radius,
                )
            }
        };
        let ger_radius = radius.unwrap_or(threshold);
        if !(ger_radius.is_finite() && ger_radius >= 0.0) {
            return Err(("ger.radius", format!("{ger_radius} is not a radius")));
        }
        let ker = match self.ker {
            None => None,
            Some(k) => Some(k.check(self.obs_dim, self.goal_dim, self.action_dim)?),
        };
        Ok(Task {
            env_id: self.env_id,
            obs_dim: self.obs_dim,
            goal_dim: self.goal_dim,
            action_dim: self.action_dim,
            distance_threshold: self.distance_threshold as f32,
            reward: self.reward,
            goal_augment,
            ger_radius,
            ker,
        })
    }
}

impl KerEntry {
    fn check(
        self,
        obs_dim: usize,
        goal_dim: usize,
        action_dim: usize,
    ) -> Result<Symmetry, Refusal> {
        if goal_dim != 3 {
            return Err((
                "ker",
                format!("KER reflects goals as points, so goal_dim must be 3, not {goal_dim}"),
            ));
        }
        if !self.pivot.iter().all(|c| c.is_finite()) {
            return Err(("ker.pivot", "must be finite".into()));
        }
        if !(self.theta_max.is_finite() && self.theta_max >= 0.0) {
            return Err((
                "ker.theta_max",
                format!("{} is not an angle ≥ 0", self.theta_max),
            ));
        }
        let workspace = Workspace {
            x: range("ker.workspace.x", self.workspace.x)?,
            y: range("ker.workspace.y", self.workspace.y)?,
        };
        let mut layout = Vec::new();
        for (field, kind, starts) in [
            ("ker.points", SlotKind::Point, &self.points),
            ("ker.vectors", SlotKind::Vector, &self.vectors),
            (
                "ker.pseudovectors",
                SlotKind::Pseudovector,
                &self.pseudovectors,
            ),
            (
                "ker.orientations",
                SlotKind::Orientation,
                &self.orientations,
            ),
            ("ker.finger_pairs", SlotKind::FingerPair, &self.finger_pairs),
            ("ker.scalars", SlotKind::Scalar, &self.scalars),
        ] {
            for &start in starts {
                if start + kind.width() > obs_dim {
                    return Err((
                        field,
                        format!(
                            "slot {start}..{} runs past obs_dim {obs_dim}",
                            start + kind.width()
                        ),
                    ));
                }
                layout.push((field, Slot { kind, start }));
            }
        }
        let mut owner: Vec<Option<&'static str>> = vec![None; obs_dim];
        for &(field, slot) in &layout {
            for (i, o) in owner[slot.start..slot.start + slot.width()]
                .iter_mut()
                .enumerate()
            {
                if let Some(other) = o {
                    return Err((
                        field,
                        format!(
                            "slot at {} overlaps {other} at float {}",
                            slot.start,
                            slot.start + i
                        ),
                    ));
                }
                *o = Some(field);
            }
        }
        if let Some(free) = owner.iter().position(Option::is_none) {
            return Err((
                "ker",
                format!(
                    "observation float {free} is in no slot; name every float (scalars for \
                     those a reflection leaves alone)"
                ),
            ));
        }
        let mut taken = vec![false; action_dim];
        for &start in &self.action_vectors {
            let span = start..start + 3;
            if span.end > action_dim || taken[span.clone()].iter().any(|&t| t) {
                return Err((
                    "ker.action_vectors",
                    format!(
                        "vector at {start} runs past action_dim {action_dim} or overlaps another"
                    ),
                ));
            }
            taken[span].fill(true);
        }
        layout.sort_by_key(|(_, s)| s.start);
        Ok(Symmetry {
            layout: layout.into_iter().map(|(_, s)| s).collect(),
            action_vectors: self.action_vectors,
            pivot: self.pivot,
            theta_max: self.theta_max,
            workspace,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_table_is_the_four_fetch_tasks() {
        let table = TaskTable::builtin();
        assert_eq!(
            table.known_ids(),
            "FetchReach-v4, FetchPush-v4, FetchPickAndPlace-v4, FetchSlide-v4"
        );
        let slide = table.find("FetchSlide-v4").unwrap();
        assert_eq!(slide.ker.as_ref().unwrap().theta_max, 0.0697);
        assert_eq!(slide.ger_radius, 0.05);
        assert!(table.find("FetchPush-v3").is_none());
        let push = table.find("FetchPush-v4").unwrap();
        assert_eq!((push.obs_dim, push.goal_dim, push.action_dim), (25, 3, 4));
        assert_eq!(push.ker.as_ref().unwrap().layout.len(), 9);
        assert_eq!(
            table.find("FetchReach-v4").unwrap().goal_augment,
            GoalAugment::None
        );
    }

    const MAZE: &str = r#"
[[task]]
env_id = "PointMaze_UMaze-v3"
obs_dim = 4
goal_dim = 2
action_dim = 2
distance_threshold = 0.45
reward = "zero_one"
ger = { mode = "ball" }
"#;

    #[test]
    fn a_task_without_symmetry() {
        let table = TaskTable::parse(MAZE, "maze.toml").unwrap();
        let maze = table.find("PointMaze_UMaze-v3").unwrap();
        assert!(maze.ker.is_none());
        assert_eq!(maze.reward, RewardConvention::ZeroOne);
        assert_eq!(maze.ger_radius, 0.45);
    }

    fn refusal(text: &str) -> String {
        TaskTable::parse(text, "t.toml").unwrap_err().to_string()
    }

    #[test]
    fn bad_files_name_the_line_and_field() {
        let e = refusal(&MAZE.replace("obs_dim = 4", "obs_dim = \"four\""));
        assert!(
            e.contains("t.toml") && e.contains("line 4") && e.contains("obs_dim"),
            "{e}"
        );
        let e = refusal(&MAZE.replace("zero_one", "one_zero"));
        assert!(e.contains("line 8") && e.contains("one_zero"), "{e}");
        let e = refusal(&MAZE.replace("goal_dim = 2", "goal_dim = 0"));
        assert_eq!(
            e,
            "t.toml:2: task \"PointMaze_UMaze-v3\", field `goal_dim`: must be at least 1"
        );
        let e = refusal(&MAZE.replace("obs_dim = 4", "obs_dim = 1000000000000"));
        assert!(e.contains("`obs_dim`: 1000000000000 is wider"), "{e}");
        let e = refusal(&MAZE.replace("distance_threshold = 0.45", "distance_threshold = -1"));
        assert!(e.contains("`distance_threshold`"), "{e}");
        let e = refusal(&MAZE.replace("ger = { mode = \"ball\" }", "ger = { mode = \"cone\" }"));
        assert!(e.contains("cone"), "{e}");
        let e = refusal(&format!("{MAZE}{MAZE}"));
        assert!(e.contains(":11:") && e.contains("`env_id`"), "{e}");
        let e = refusal(&MAZE.replace("reward", "rewards"));
        assert!(e.contains("rewards"), "{e}");
        assert!(refusal("").contains("no [[task]] entry"));
    }

    #[test]
    fn ker_layouts_are_checked() {
        let fetch = TaskTable::builtin_toml();
        let e = refusal(&fetch.replacen("vectors = [5]", "vectors = [4]", 1));
        assert!(e.contains("overlaps ker.vectors at float 4"), "{e}");
        let scalars = fetch.replacen("vectors = [5]", "scalars = [5, 6, 7]", 1);
        assert!(TaskTable::parse(&scalars, "t.toml").is_ok());
        let e = refusal(&fetch.replacen("finger_pairs = [3, 8]", "finger_pairs = [3]", 1));
        assert!(e.contains("float 8 is in no slot"), "{e}");
        let e = refusal(&fetch.replacen("points = [0]", "points = [9]", 1));
        assert!(e.contains("runs past obs_dim 10"), "{e}");
        let e = refusal(&fetch.replacen("action_vectors = [0]", "action_vectors = [2]", 1));
        assert!(e.contains("`ker.action_vectors`"), "{e}");
        let e = refusal(&format!(
            "{MAZE}\n[task.ker]\npivot = [0, 0, 0]\ntheta_max = 0.1\nworkspace = {{ x = [0, 1], y = [0, 1] }}\n"
        ));
        assert!(e.contains("goal_dim must be 3"), "{e}");
    }
}
