//! The store: FIFO eviction of whole episodes within capacity, ids, read-back.

use std::sync::Arc;
use std::sync::atomic::AtomicU64;

use rand::SeedableRng;
use rand::rngs::SmallRng;
use replay::episode::validate;
use replay::kaleidoscope::{KerConfig, augment};
use replay::table::Table;
use replay::task;

#[test]
fn evicts_whole_episodes_oldest_first_within_capacity() {
    let task = task::find("FetchPush-v4").unwrap();
    let mut rng = SmallRng::seed_from_u64(1);
    let table = Table::new(2_000, Arc::new(AtomicU64::new(1)));
    let mut evicted = 0;
    let mut ids = vec![];
    for _ in 0..10 {
        let real = validate(replay::synthetic::episode(task, 50, &mut rng), 1000).unwrap().data;
        let copies = augment(task, &KerConfig { workspace_check: false, ..KerConfig::default() }, &real, &mut rng).copies;
        let inserted = table.insert(real, copies);
        evicted += inserted.evicted;
        ids.push(inserted.id);
        let occ = table.occupancy();
        assert!(occ.transitions() <= 2_000, "{occ:?}");
        assert_eq!(occ.transitions() % 50, 0, "only whole episodes are stored");
    }
    assert_eq!(ids, (0..10).map(|i| 1 + 16 * i).collect::<Vec<u64>>(), "ids ascend, 16 per real episode");
    let occ = table.occupancy();
    assert_eq!(occ.transitions(), 2_000);
    assert_eq!(evicted, 160 - 40);
    let left = table.read(0, usize::MAX, false);
    assert_eq!(left.len(), 40);
    assert_eq!(left[0].id, 121, "the oldest left is right after the last evicted");
    assert!(left.windows(2).all(|w| w[0].id < w[1].id));
    let real = table.read(0, usize::MAX, true);
    assert_eq!(real.iter().map(|e| e.id).collect::<Vec<_>>(), vec![129, 145]);
    assert!(real.iter().all(|e| e.source_id == e.id));
    assert_eq!(table.read(130, 3, false).iter().map(|e| e.id).collect::<Vec<_>>(), vec![131, 132, 133]);
    assert_eq!(occ.real_episodes, 2, "{occ:?}");
    assert!(occ.bytes >= 40 * (51 * 25 + 51 * 3 + 50 * 4) * 4);
}

#[test]
fn an_empty_table_draws_nothing() {
    let table = Table::new(100, Arc::new(AtomicU64::new(1)));
    assert!(table.draw(1, &mut SmallRng::seed_from_u64(2)).is_none());
}
