//! TensorBoard event files: each progress row's scalars, so that `tensorboard --logdir
//! runs/` shows a run's curves beside the actors' (which tensorboardX writes in the same
//! format).
//!
//! The format is TensorFlow's record file of `Event` protos (tensorflow's `event.proto`
//! and `summary.proto`): each record is the payload's length (u64, little-endian), the
//! masked CRC-32C of those 8 bytes, the payload, and the payload's masked CRC-32C. The
//! first event names the file version; each later one holds scalars. Only the fields
//! written are declared here, with TensorFlow's field numbers. The step of every scalar
//! is the real env steps, the x axis of a learning curve.

use std::fs::{self, File};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use prost::Message;

use crate::progress::{Progress, ProgressSink};

#[derive(Clone, PartialEq, prost::Message)]
struct Event {
    #[prost(double, tag = "1")]
    wall_time: f64,
    #[prost(int64, tag = "2")]
    step: i64,
    #[prost(oneof = "What", tags = "3, 5")]
    what: Option<What>,
}

#[derive(Clone, PartialEq, prost::Oneof)]
enum What {
    #[prost(string, tag = "3")]
    FileVersion(String),
    #[prost(message, tag = "5")]
    Summary(Summary),
}

#[derive(Clone, PartialEq, prost::Message)]
struct Summary {
    #[prost(message, repeated, tag = "1")]
    value: Vec<Value>,
}

#[derive(Clone, PartialEq, prost::Message)]
struct Value {
    #[prost(string, tag = "1")]
    tag: String,
    /// Optional, so that a 0.0 is written (a scalar with no value set is dropped).
    #[prost(float, optional, tag = "2")]
    simple_value: Option<f32>,
}

/// TensorFlow's CRC mask, which keeps a CRC of data that holds CRCs well distributed.
fn masked_crc(bytes: &[u8]) -> u32 {
    let crc = crc32c::crc32c(bytes);
    crc.rotate_right(15).wrapping_add(0xa282_ead8)
}

/// Appends events to a new `events.out.tfevents.*` file in a folder.
pub struct EventWriter {
    file: BufWriter<File>,
    path: PathBuf,
}

impl EventWriter {
    /// A new event file in `dir` (made if missing), named as TensorFlow names its own.
    pub fn create(dir: &Path) -> io::Result<Self> {
        fs::create_dir_all(dir)?;
        let now = unix_time();
        let path = dir.join(format!(
            "events.out.tfevents.{}.ker-learner.{}",
            now as u64,
            std::process::id()
        ));
        let mut w = Self {
            file: BufWriter::new(File::create(&path)?),
            path,
        };
        w.write_event(&Event {
            wall_time: now,
            step: 0,
            what: Some(What::FileVersion("brain.Event:2".into())),
        })?;
        w.file.flush()?;
        Ok(w)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// One event holding `scalars` (tag, value) at `step`; flushed, so TensorBoard sees it.
    pub fn scalars(&mut self, step: u64, scalars: &[(&str, f64)]) -> io::Result<()> {
        let value = scalars
            .iter()
            .filter(|(_, v)| v.is_finite())
            .map(|&(tag, v)| Value {
                tag: tag.to_owned(),
                simple_value: Some(v as f32),
            })
            .collect();
        self.write_event(&Event {
            wall_time: unix_time(),
            step: step as i64,
            what: Some(What::Summary(Summary { value })),
        })?;
        self.file.flush()
    }

    fn write_event(&mut self, event: &Event) -> io::Result<()> {
        let payload = event.encode_to_vec();
        let len = (payload.len() as u64).to_le_bytes();
        self.file.write_all(&len)?;
        self.file.write_all(&masked_crc(&len).to_le_bytes())?;
        self.file.write_all(&payload)?;
        self.file.write_all(&masked_crc(&payload).to_le_bytes())
    }
}

fn unix_time() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// The learner's scalars, tagged by group (TensorBoard's sections).
impl ProgressSink for EventWriter {
    fn write(&mut self, p: &Progress) -> io::Result<()> {
        let r = &p.row;
        let l = &p.losses;
        let mut scalars = vec![
            ("loss/critic", l.critic_loss as f64),
            ("loss/actor", l.actor_loss as f64),
            ("q/mean", l.q_mean as f64),
            ("q/target_mean", l.target_q_mean as f64),
            ("grad_norm/critic", l.critic_grad_norm as f64),
            ("grad_norm/actor", l.actor_grad_norm as f64),
            ("learner/updates_per_s", r.updates_per_s),
            ("learner/wait_fraction", r.wait_fraction),
            ("learner/updates", r.updates as f64),
            ("learner/policy_version", r.policy_version as f64),
            ("replay/samples_per_insert", r.samples_per_insert),
            ("replay/env_steps", r.env_steps as f64),
            ("success/train", r.train_success),
        ];
        if let Some(e) = r.eval_success {
            scalars.push(("success/eval", e));
        }
        if let (Some(alpha), Some(log_prob)) = (l.alpha, l.log_prob_mean) {
            scalars.push(("entropy/alpha", alpha as f64));
            scalars.push(("entropy/log_prob_mean", log_prob as f64));
        }
        self.scalars(r.env_steps, &scalars)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The CRC-32C check value (RFC 3720), 0xe3069283, and TensorFlow's mask of it,
    /// ((crc >> 15) | (crc << 17)) + 0xa282ead8, worked out by hand.
    #[test]
    fn the_crc_is_castagnoli_masked_as_tensorflow_masks_it() {
        assert_eq!(crc32c::crc32c(b"123456789"), 0xe306_9283);
        assert_eq!(masked_crc(b"123456789"), 0xc78a_b0e5);
    }

    #[test]
    fn records_are_framed_with_their_length_and_checksums() {
        let dir = std::env::temp_dir().join(format!("ker-tb-{}", std::process::id()));
        let mut w = EventWriter::create(&dir).unwrap();
        w.scalars(1000, &[("success/eval", 0.0), ("loss/critic", f64::NAN)])
            .unwrap();
        let bytes = fs::read(w.path()).unwrap();
        let mut at = 0;
        let mut events = vec![];
        while at < bytes.len() {
            let len = u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap()) as usize;
            let crc = u32::from_le_bytes(bytes[at + 8..at + 12].try_into().unwrap());
            assert_eq!(crc, masked_crc(&bytes[at..at + 8]));
            let payload = &bytes[at + 12..at + 12 + len];
            let crc = u32::from_le_bytes(bytes[at + 12 + len..at + 16 + len].try_into().unwrap());
            assert_eq!(crc, masked_crc(payload));
            events.push(Event::decode(payload).unwrap());
            at += 16 + len;
        }
        assert_eq!(events.len(), 2);
        assert_eq!(
            events[0].what,
            Some(What::FileVersion("brain.Event:2".into()))
        );
        let Some(What::Summary(s)) = &events[1].what else {
            panic!("the second event holds the scalars")
        };
        assert_eq!(events[1].step, 1000);
        assert_eq!(s.value.len(), 1, "a NaN is left out");
        assert_eq!(s.value[0].simple_value, Some(0.0), "a zero is written");
        fs::remove_dir_all(&dir).unwrap();
    }
}
