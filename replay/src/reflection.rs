//! The maths of KER: reflections through vertical planes and rotations about a vertical
//! axis, applied to every part of a Fetch episode (`docs/DESIGN.md` §3).
//!
//! A reflection through the vertical plane through the pivot b at angle θ to the x axis is
//! `S = Rz(θ)·M·Rz(−θ) = Rz(2θ)·M` with `M = diag(1, −1, 1)`. Then
//! - points: `p' = S·(p − b) + b`; free vectors: `v' = S·v`;
//! - angular velocities (pseudovectors): `ω' = det(S)·S·ω`;
//! - orientations: `R' = S·R·M` for a mirror (a cube is symmetric under its own body-frame
//!   y-mirror, so this is again a proper rotation), `R' = S·R` for a rotation, computed on
//!   rotation matrices rather than by adding angles to Euler angles;
//! - finger joints: a mirror swaps left and right.
//!
//! All arithmetic is in f64; episodes are stored as f32.

use ker_proto::v1 as pb;

use crate::episode::EpisodeData;
use crate::task::{SlotKind, Symmetry};

pub type Mat3 = [[f64; 3]; 3];

const MIRROR_Y: Mat3 = [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]];

/// What a stored trajectory is relative to the real one it came from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Transform {
    Identity,
    /// Through the vertical plane at this angle (radians) to the x axis.
    Reflection(f64),
    /// About the vertical axis through the pivot by this angle (radians).
    Rotation(f64),
}

impl Transform {
    /// The linear part, acting on coordinates relative to the pivot.
    pub fn matrix(&self) -> Mat3 {
        match *self {
            Transform::Identity => rot_z(0.0),
            Transform::Reflection(theta) => mat_mul(&rot_z(2.0 * theta), &MIRROR_Y),
            Transform::Rotation(phi) => rot_z(phi),
        }
    }

    /// Whether the transform reverses handedness (det = −1).
    pub fn is_mirror(&self) -> bool {
        matches!(self, Transform::Reflection(_))
    }

    /// The angle the proto's `StoredEpisode.angle` reports.
    pub fn angle(&self) -> f64 {
        match *self {
            Transform::Identity => 0.0,
            Transform::Reflection(a) | Transform::Rotation(a) => a,
        }
    }

    /// As the wire, checkpoints and the log carry it: kind and angle.
    pub fn to_proto(self) -> (pb::TransformKind, f64) {
        let kind = match self {
            Transform::Identity => pb::TransformKind::Identity,
            Transform::Reflection(_) => pb::TransformKind::Reflection,
            Transform::Rotation(_) => pb::TransformKind::Rotation,
        };
        (kind, self.angle())
    }

    /// The inverse of [`Transform::to_proto`]; None for a kind this server does not know or
    /// an angle that is not finite.
    pub fn from_proto(kind: i32, angle: f64) -> Option<Self> {
        if !angle.is_finite() {
            return None;
        }
        match pb::TransformKind::try_from(kind).ok()? {
            pb::TransformKind::Identity => Some(Transform::Identity),
            pb::TransformKind::Reflection => Some(Transform::Reflection(angle)),
            pb::TransformKind::Rotation => Some(Transform::Rotation(angle)),
        }
    }

    /// The same transform applied after the θ = 0 mirror `M` of the table: `M·S`.
    /// A reflection at θ becomes a rotation by −2θ; the identity becomes `M` itself.
    pub fn mirrored(&self) -> Transform {
        match *self {
            Transform::Identity => Transform::Reflection(0.0),
            Transform::Reflection(theta) => Transform::Rotation(-2.0 * theta),
            Transform::Rotation(phi) => Transform::Reflection(-phi / 2.0),
        }
    }
}

/// One transition's rows as a minibatch holds them: what KER at sample time moves.
pub struct TransitionMut<'a> {
    pub observation: &'a mut [f32],
    pub next_observation: &'a mut [f32],
    pub achieved_goal: &'a mut [f32],
    pub next_achieved_goal: &'a mut [f32],
    pub action: &'a mut [f32],
    /// The goal it is trained toward (the episode's, or HER's future achieved goal).
    pub goal: &'a mut [f32],
}

/// A transform bound to a pivot, ready to apply to vectors.
#[derive(Debug, Clone, Copy)]
pub struct Isometry {
    linear: Mat3,
    pivot: [f64; 3],
    mirror: bool,
}

impl Isometry {
    pub fn new(transform: Transform, symmetry: &Symmetry) -> Self {
        Self {
            linear: transform.matrix(),
            pivot: symmetry.pivot,
            mirror: transform.is_mirror(),
        }
    }

    pub fn point(&self, p: [f64; 3]) -> [f64; 3] {
        let rel = [
            p[0] - self.pivot[0],
            p[1] - self.pivot[1],
            p[2] - self.pivot[2],
        ];
        let out = mat_vec(&self.linear, rel);
        [
            out[0] + self.pivot[0],
            out[1] + self.pivot[1],
            out[2] + self.pivot[2],
        ]
    }

    pub fn vector(&self, v: [f64; 3]) -> [f64; 3] {
        mat_vec(&self.linear, v)
    }

    pub fn pseudovector(&self, w: [f64; 3]) -> [f64; 3] {
        let out = mat_vec(&self.linear, w);
        if self.mirror { out.map(|c| -c) } else { out }
    }

    /// Euler angles in, Euler angles out, through rotation matrices.
    pub fn orientation(&self, euler: [f64; 3]) -> [f64; 3] {
        let rotated = mat_mul(&self.linear, &euler_to_mat(euler));
        let proper = if self.mirror {
            mat_mul(&rotated, &MIRROR_Y)
        } else {
            rotated
        };
        mat_to_euler(&proper)
    }

    /// One observation row, slot by slot as the task's layout says.
    pub fn observation(&self, symmetry: &Symmetry, row: &[f32], out: &mut [f32]) {
        for slot in &symmetry.layout {
            let s = slot.start;
            match slot.kind {
                SlotKind::Scalar => out[s] = row[s],
                SlotKind::FingerPair => {
                    let (a, b) = (row[s], row[s + 1]);
                    (out[s], out[s + 1]) = if self.mirror { (b, a) } else { (a, b) };
                }
                kind => {
                    let v = read3(&row[s..s + 3]);
                    let t = match kind {
                        SlotKind::Point => self.point(v),
                        SlotKind::Vector => self.vector(v),
                        SlotKind::Pseudovector => self.pseudovector(v),
                        SlotKind::Orientation => self.orientation(v),
                        SlotKind::FingerPair | SlotKind::Scalar => unreachable!("handled above"),
                    };
                    write3(t, &mut out[s..s + 3]);
                }
            }
        }
    }

    /// The whole episode: observations, achieved and desired goals (points: the task
    /// table refuses KER for goals that are not 3 wide), and actions (the mocap
    /// displacement is a free vector; the gripper command is unchanged).
    pub fn episode(&self, symmetry: &Symmetry, ep: &EpisodeData) -> EpisodeData {
        let d = ep.observations.len() / (ep.steps() + 1);
        let a = ep.actions.len() / ep.steps().max(1);
        let mut out = ep.clone();
        for (src, dst) in ep
            .observations
            .chunks_exact(d)
            .zip(out.observations.chunks_exact_mut(d))
        {
            self.observation(symmetry, src, dst);
        }
        for (src, dst) in ep
            .achieved_goals
            .chunks_exact(3)
            .zip(out.achieved_goals.chunks_exact_mut(3))
        {
            write3(self.point(read3(src)), dst);
        }
        write3(self.point(read3(&ep.desired_goal)), &mut out.desired_goal);
        for (src, dst) in ep
            .actions
            .chunks_exact(a)
            .zip(out.actions.chunks_exact_mut(a))
        {
            for &v in &symmetry.action_vectors {
                write3(self.vector(read3(&src[v..v + 3])), &mut dst[v..v + 3]);
            }
        }
        out
    }
}

impl Isometry {
    /// One transition in place, every part as [`Isometry::episode`] moves it; `scratch`
    /// holds an observation's copy (no allocation per transition).
    pub fn transition(&self, symmetry: &Symmetry, rows: TransitionMut<'_>, scratch: &mut Vec<f32>) {
        for obs in [rows.observation, rows.next_observation] {
            scratch.clear();
            scratch.extend_from_slice(obs);
            self.observation(symmetry, scratch, obs);
        }
        for p in [rows.achieved_goal, rows.next_achieved_goal, rows.goal] {
            write3(self.point(read3(p)), p);
        }
        for &v in &symmetry.action_vectors {
            let moved = self.vector(read3(&rows.action[v..v + 3]));
            write3(moved, &mut rows.action[v..v + 3]);
        }
    }
}

pub(crate) fn read3(s: &[f32]) -> [f64; 3] {
    [s[0] as f64, s[1] as f64, s[2] as f64]
}

fn write3(v: [f64; 3], out: &mut [f32]) {
    for (o, x) in out.iter_mut().zip(v) {
        *o = x as f32;
    }
}

pub fn rot_z(a: f64) -> Mat3 {
    let (s, c) = a.sin_cos();
    [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
}

pub fn mat_mul(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut out = [[0.0; 3]; 3];
    for (i, row) in out.iter_mut().enumerate() {
        for (j, cell) in row.iter_mut().enumerate() {
            *cell = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    out
}

pub fn mat_vec(a: &Mat3, v: [f64; 3]) -> [f64; 3] {
    [0, 1, 2].map(|i| a[i][0] * v[0] + a[i][1] * v[1] + a[i][2] * v[2])
}

pub fn det(a: &Mat3) -> f64 {
    a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
        - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
        + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0])
}

/// gymnasium-robotics' `rotations.euler2mat`.
pub fn euler_to_mat(euler: [f64; 3]) -> Mat3 {
    let (ai, aj, ak) = (-euler[2], -euler[1], -euler[0]);
    let (si, ci) = ai.sin_cos();
    let (sj, cj) = aj.sin_cos();
    let (sk, ck) = ak.sin_cos();
    let (cc, cs, sc, ss) = (ci * ck, ci * sk, si * ck, si * sk);
    [
        [cj * ci, cj * si, -sj],
        [sj * cs - sc, sj * ss + cc, cj * sk],
        [sj * cc + ss, sj * sc - cs, cj * ck],
    ]
}

/// gymnasium-robotics' `rotations.mat2euler` (the observation's object_rot).
pub fn mat_to_euler(m: &Mat3) -> [f64; 3] {
    const EPS4: f64 = f64::EPSILON * 4.0;
    let cy = (m[2][2] * m[2][2] + m[1][2] * m[1][2]).sqrt();
    if cy > EPS4 {
        [
            -m[1][2].atan2(m[2][2]),
            -(-m[0][2]).atan2(cy),
            -m[0][1].atan2(m[0][0]),
        ]
    } else {
        [0.0, -(-m[0][2]).atan2(cy), -(-m[1][0]).atan2(m[1][1])]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matrices_have_the_right_determinant() {
        assert!((det(&Transform::Reflection(0.3).matrix()) + 1.0).abs() < 1e-12);
        assert!((det(&Transform::Rotation(0.3).matrix()) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn mirrored_composes_with_the_table_mirror() {
        for t in [
            Transform::Identity,
            Transform::Reflection(0.1),
            Transform::Rotation(-0.2),
        ] {
            let expect = mat_mul(&MIRROR_Y, &t.matrix());
            let got = t.mirrored().matrix();
            for i in 0..3 {
                for j in 0..3 {
                    assert!((expect[i][j] - got[i][j]).abs() < 1e-12, "{t:?}");
                }
            }
        }
    }

    #[test]
    fn euler_round_trip() {
        for e in [[0.1, -0.2, 0.3], [0.0, 0.0, 3.0], [-1.2, 0.7, -2.5]] {
            let back = mat_to_euler(&euler_to_mat(e));
            for k in 0..3 {
                assert!((back[k] - e[k]).abs() < 1e-9, "{e:?} -> {back:?}");
            }
        }
    }

    #[test]
    fn yaw_only_euler_is_rot_z() {
        let m = euler_to_mat([0.0, 0.0, 0.4]);
        let r = rot_z(0.4);
        for i in 0..3 {
            for j in 0..3 {
                assert!((m[i][j] - r[i][j]).abs() < 1e-12);
            }
        }
    }
}
