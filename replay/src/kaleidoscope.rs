//! Kaleidoscope Experience Replay: which copies of a real episode are stored, and the check
//! that a copy stays over the table; and KER at sample time (`replay serve --ker-at
//! sample`), the alternative the paper's footnote finds worse: one transform of the same set
//! per sampled transition, nothing stored.

use rand::Rng;

use crate::episode::EpisodeData;
use crate::reflection::{Isometry, Transform, TransitionMut, read3};
use crate::task::Symmetry;

/// The set of copies made of every real episode.
///
/// The default is the authors' code with n_KER = 8: the real episode, 7 reflections at
/// θ ~ U(0, θmax), and the θ = 0 mirror of each of those 8 — 16 trajectories in all (the
/// mirror of a reflection at θ is a rotation by −2θ about the pivot). The paper's text
/// ("n random symmetries") is `reflections = n, mirror = false`. KER is off with
/// `reflections = 0, mirror = false`. Users give the count (`with_trajectories`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KerConfig {
    /// Random reflection planes per real episode.
    pub reflections: usize,
    /// Also store the table's own mirror (θ = 0) of the real episode and of every reflection.
    pub mirror: bool,
    /// Refuse copies that leave the table where the real episode did not.
    pub workspace_check: bool,
}

impl Default for KerConfig {
    fn default() -> Self {
        Self {
            reflections: 7,
            mirror: true,
            workspace_check: true,
        }
    }
}

/// A count of trajectories per real episode that no set of copies gives (`--ker-trajectories`).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrajectoriesError {
    #[error(
        "--ker-trajectories 0: the count includes the real episode, so it is at least 1 (1 turns KER off)"
    )]
    Zero,
    #[error(
        "--ker-trajectories {0} with --ker-mirror true: each trajectory comes with its mirror, so the count is even; \
         give {even}, or --ker-mirror false for the real episode and {reflections} reflections",
        even = .0 + 1,
        reflections = .0 - 1
    )]
    OddWithMirror(usize),
}

impl KerConfig {
    /// The set that stores `trajectories` per real episode, the real one included, as users
    /// count them: with `mirror`, the real episode, `trajectories / 2 − 1` reflections and
    /// the mirror of each of those (so an even count); without, the real episode and
    /// `trajectories − 1` reflections. 1 is KER off, whatever `mirror` says.
    pub fn with_trajectories(
        trajectories: usize,
        mirror: bool,
        workspace_check: bool,
    ) -> Result<Self, TrajectoriesError> {
        let (reflections, mirror) = match (trajectories, mirror) {
            (0, _) => return Err(TrajectoriesError::Zero),
            (1, _) => (0, false),
            (n, true) if n % 2 == 1 => return Err(TrajectoriesError::OddWithMirror(n)),
            (n, true) => (n / 2 - 1, true),
            (n, false) => (n - 1, false),
        };
        Ok(Self {
            reflections,
            mirror,
            workspace_check,
        })
    }

    /// Trajectories stored per real episode when none is refused, the real one included.
    pub fn trajectories(&self) -> usize {
        (1 + self.reflections) * if self.mirror { 2 } else { 1 }
    }

    /// The transforms of the copies (not the identity), drawn fresh for each episode.
    pub fn draw(&self, symmetry: &Symmetry, rng: &mut impl Rng) -> Vec<Transform> {
        let mut out: Vec<Transform> = (0..self.reflections)
            .map(|_| Transform::Reflection(rng.random::<f64>() * symmetry.theta_max))
            .collect();
        if self.mirror {
            let mirrors: Vec<Transform> = std::iter::once(Transform::Identity)
                .chain(out.iter().copied())
                .map(|t| t.mirrored())
                .collect();
            out.extend(mirrors);
        }
        out
    }

    /// One transform of the set [`KerConfig::draw`] makes for an episode, the identity (the
    /// real episode) included: each of the `trajectories()` equally likely.
    pub fn draw_one(&self, symmetry: &Symmetry, rng: &mut impl Rng) -> Transform {
        let base = if rng.random_range(0..=self.reflections) == 0 {
            Transform::Identity
        } else {
            Transform::Reflection(rng.random::<f64>() * symmetry.theta_max)
        };
        if self.mirror && rng.random::<bool>() {
            base.mirrored()
        } else {
            base
        }
    }
}

/// Transforms KER at sample time tries on one transition before it keeps the real one.
const SAMPLE_DRAWS: usize = 16;

/// KER at sample time: moves one sampled transition by a transform drawn as
/// [`KerConfig::draw_one`] does, and returns it. With the workspace check on, a transform
/// that takes a goal point (either achieved goal, or the goal) off the table where it was
/// on it is drawn again, as a refused copy is never stored; after `SAMPLE_DRAWS` refusals
/// the transition stays real.
pub fn reflect_transition(
    symmetry: &Symmetry,
    config: &KerConfig,
    rows: TransitionMut<'_>,
    scratch: &mut Vec<f32>,
    rng: &mut impl Rng,
) -> Transform {
    let points = [&*rows.achieved_goal, &*rows.next_achieved_goal, &*rows.goal].map(read3);
    for _ in 0..SAMPLE_DRAWS {
        let transform = config.draw_one(symmetry, rng);
        if transform == Transform::Identity {
            return transform;
        }
        let iso = Isometry::new(transform, symmetry);
        let moved_off = |&p: &[f64; 3]| leaves(symmetry, p, iso.point(p));
        if config.workspace_check && points.iter().any(moved_off) {
            continue;
        }
        iso.transition(symmetry, rows, scratch);
        return transform;
    }
    Transform::Identity
}

/// A KER copy of a real episode.
#[derive(Debug, Clone)]
pub struct KerCopy {
    pub transform: Transform,
    pub data: EpisodeData,
}

/// The outcome of augmenting one real episode.
#[derive(Debug, Default)]
pub struct Augmented {
    pub copies: Vec<KerCopy>,
    /// Copies refused by the workspace check.
    pub rejected: usize,
}

/// Makes the copies of `real`; runs without any lock held. A task without a symmetry
/// gets none.
pub fn augment(
    symmetry: Option<&Symmetry>,
    config: &KerConfig,
    real: &EpisodeData,
    rng: &mut impl Rng,
) -> Augmented {
    let mut result = Augmented::default();
    let Some(symmetry) = symmetry else {
        return result;
    };
    for transform in config.draw(symmetry, rng) {
        let data = Isometry::new(transform, symmetry).episode(symmetry, real);
        if config.workspace_check && leaves_workspace(symmetry, real, &data) {
            result.rejected += 1;
        } else {
            result.copies.push(KerCopy { transform, data });
        }
    }
    result
}

/// True when some goal point (achieved or desired) is over the table in the real episode
/// but not in the copy. Achieved goals are the object (the gripper for Reach), so this
/// checks that the object stays on the table wherever it was on it.
pub fn leaves_workspace(symmetry: &Symmetry, real: &EpisodeData, copy: &EpisodeData) -> bool {
    fn points(e: &EpisodeData) -> impl Iterator<Item = &[f32]> {
        e.achieved_goals
            .chunks_exact(3)
            .chain(std::iter::once(&e.desired_goal[..]))
    }
    points(real)
        .zip(points(copy))
        .any(|(was, is)| leaves(symmetry, read3(was), read3(is)))
}

/// The workspace check of one goal point: over the table where it `was`, not where it `is`.
fn leaves(symmetry: &Symmetry, was: [f64; 3], is: [f64; 3]) -> bool {
    let inside = |p: [f64; 3]| symmetry.workspace.contains(p[0], p[1]);
    inside(was) && !inside(is)
}
