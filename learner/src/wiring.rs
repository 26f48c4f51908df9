//! What the trainer reads and where its policies go, as two small interfaces (Acme's
//! iterator of samples and its variable client): a [`BatchSource`] of minibatches, with the
//! stats of the table they come from, and a [`PolicySink`]. Over the network they are the
//! replay server's sample stream (`prefetch::ReplayBatches`) and the policy service's
//! `Publisher`; [`QueuedBatches`] is a source in memory, so the loop runs without a network.

use std::collections::VecDeque;

use ker_proto::v1 as pb;

use crate::batch::TrainBatch;

/// Minibatches for the training step.
pub trait BatchSource {
    /// The next minibatch, waiting for it if need be; None once there are no more (the
    /// run was stopped, or the source is closed).
    fn next_batch(&mut self) -> Option<TrainBatch>;
    /// The sampled table's stats, for a progress row; None while they cannot be had (that
    /// window writes no row).
    fn table_stats(&mut self) -> Option<pb::TableStats>;
}

/// Where each published policy goes.
pub trait PolicySink {
    fn publish(&self, policy: pb::Policy);
}

/// A source of batches held in memory, served in order, with fixed stats.
#[derive(Debug, Default)]
pub struct QueuedBatches {
    pub batches: VecDeque<TrainBatch>,
    /// What `table_stats` answers.
    pub stats: Option<pb::TableStats>,
}

impl From<Vec<TrainBatch>> for QueuedBatches {
    fn from(batches: Vec<TrainBatch>) -> Self {
        Self {
            batches: batches.into(),
            stats: None,
        }
    }
}

impl BatchSource for QueuedBatches {
    fn next_batch(&mut self) -> Option<TrainBatch> {
        self.batches.pop_front()
    }

    fn table_stats(&mut self) -> Option<pb::TableStats> {
        self.stats.clone()
    }
}
