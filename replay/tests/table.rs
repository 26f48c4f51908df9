//! The store: FIFO eviction of whole episodes within capacity, ids, read-back.

use rand::SeedableRng;
use rand::rngs::SmallRng;
use replay::episode::validate;
use replay::kaleidoscope::{KerConfig, augment};
use replay::table::Table;
use replay::task::TaskTable;

#[test]
fn evicts_whole_episodes_oldest_first_within_capacity() {
    let task = TaskTable::builtin().find("FetchPush-v4").unwrap();
    let mut rng = SmallRng::seed_from_u64(1);
    let table = Table::new(2_000, task, 1000, Default::default());
    let mut evicted = 0;
    let mut ids = vec![];
    for _ in 0..10 {
        let real = validate(
            replay::synthetic::episode(task, 50, &mut rng),
            TaskTable::builtin(),
            1000,
        )
        .unwrap()
        .data;
        let copies = augment(
            task.ker.as_ref(),
            &KerConfig {
                workspace_check: false,
                ..KerConfig::default()
            },
            &real,
            &mut rng,
        )
        .copies;
        let inserted = table.insert(real, copies);
        evicted += inserted.evicted;
        ids.push(inserted.id);
        let occ = table.occupancy();
        assert!(occ.transitions() <= 2_000, "{occ:?}");
        assert_eq!(occ.transitions() % 50, 0, "only whole episodes are stored");
    }
    assert_eq!(
        ids,
        (0..10).map(|i| 1 + 16 * i).collect::<Vec<u64>>(),
        "ids ascend, 16 per real episode"
    );
    let occ = table.occupancy();
    assert_eq!(occ.transitions(), 2_000);
    assert_eq!(evicted, 160 - 40);
    let left = table.read(0, usize::MAX, false);
    assert_eq!(left.len(), 40);
    assert_eq!(
        left[0].0.id, 121,
        "the oldest left is right after the last evicted"
    );
    assert!(left.windows(2).all(|w| w[0].0.id < w[1].0.id));
    let real = table.read(0, usize::MAX, true);
    assert_eq!(
        real.iter().map(|e| e.0.id).collect::<Vec<_>>(),
        vec![129, 145]
    );
    assert!(real.iter().all(|e| e.0.source_id == e.0.id));
    assert_eq!(
        table
            .read(130, 3, false)
            .iter()
            .map(|e| e.0.id)
            .collect::<Vec<_>>(),
        vec![131, 132, 133]
    );
    assert_eq!(occ.real_episodes, 2, "{occ:?}");
    assert!(occ.bytes >= 40 * (51 * 25 + 51 * 3 + 51 * 4) * 4);
}

#[test]
fn the_ring_wraps_and_read_back_matches_what_was_stored() {
    let task = TaskTable::builtin().find("FetchReach-v4").unwrap();
    let mut rng = SmallRng::seed_from_u64(2);
    // Episodes of varied length force wraps at uneven places.
    let table = Table::new(500, task, 60, Default::default());
    let mut sent = std::collections::VecDeque::new();
    for i in 0..200 {
        let data = validate(
            replay::synthetic::episode(task, 5 + (i * 7) % 55, &mut rng),
            TaskTable::builtin(),
            1000,
        )
        .unwrap()
        .data;
        let id = table.insert(data.clone(), vec![]).id;
        sent.push_back((id, data));
        let occ = table.occupancy();
        assert!(occ.transitions() <= 500);
        let stored = table.read(0, usize::MAX, false);
        while sent.front().is_some_and(|(id, _)| *id < stored[0].0.id) {
            sent.pop_front();
        }
        assert_eq!(stored.len(), sent.len(), "evictions are oldest first");
        for ((meta, data), (id, want)) in stored.iter().zip(&sent) {
            assert_eq!((meta.id, data), (*id, want));
        }
    }
    // Row limits may evict before the transition capacity; never by much.
    assert!(table.occupancy().transitions() > 500 - 2 * 60);
}

/// The ring is reserved whole (pages never written cost nothing), so the memory figure
/// counts the rows written: each 50-step episode adds its 51 rows of 32 floats and their
/// 51 success flags, and nothing jumps ahead to an allocation's size.
#[test]
fn the_memory_figure_counts_the_rows_written() {
    let task = TaskTable::builtin().find("FetchPush-v4").unwrap();
    let mut rng = SmallRng::seed_from_u64(3);
    let table = Table::new(1_000_000, task, 1000, Default::default());
    assert_eq!(table.occupancy().bytes, 0);
    let row = (4 * (task.obs_dim + task.goal_dim + task.action_dim) + 1) as u64;
    for k in 1..=2_000u64 {
        let data = validate(
            replay::synthetic::episode(task, 50, &mut rng),
            TaskTable::builtin(),
            1000,
        )
        .unwrap()
        .data;
        table.insert(data, vec![]);
        assert_eq!(table.occupancy().bytes, k * 51 * row, "after {k} episodes");
    }
}
