//! The samples-per-insert limiter: both sides progress, each waits when ahead. The tests
//! on one thread wait for a state, not for time: a spawned side runs whenever the test
//! yields, so each check sees what the limiter holds once the other side has blocked.

use std::sync::Arc;
use std::time::Duration;

use replay::rate_limiter::{InsertPolicy, RateLimiter, RateLimiterConfig};
use tokio::time::{Instant, timeout};

fn soon(ms: u64) -> Instant {
    Instant::now() + Duration::from_millis(ms)
}

/// Yields to the spawned tasks until `ready` holds (they run on this thread only then).
async fn until(what: &str, ready: impl Fn() -> bool) {
    for _ in 0..10_000 {
        if ready() {
            return;
        }
        tokio::task::yield_now().await;
    }
    panic!("never came: {what}");
}

#[tokio::test]
async fn sampling_waits_for_the_minimum_size() {
    let l = RateLimiter::new(RateLimiterConfig {
        min_size: 100,
        ..Default::default()
    });
    let err = l.sample(256, soon(20)).await.unwrap_err();
    assert!(err.0.contains("0 of the 100"), "{err}");
    l.insert(50).await;
    assert!(l.sample(256, soon(20)).await.is_err());
    l.insert(50).await;
    l.sample(256, soon(20)).await.unwrap();
    assert_eq!(l.state().sampled, 256);
}

#[tokio::test]
async fn a_learner_ahead_waits_until_an_insert_lets_it_go() {
    let config = RateLimiterConfig {
        min_size: 1,
        samples_per_insert: 2.0,
        tolerance: 100.0,
        insert_policy: InsertPolicy::Wait,
    };
    let l = Arc::new(RateLimiter::new(config));
    l.insert(50).await;
    // 2 × 50 = 100 owed; the learner may run up to 100 ahead: 200 sampled is the edge.
    l.sample(150, soon(10)).await.unwrap();
    l.sample(150, soon(10)).await.unwrap();
    assert!(
        l.sample(1, soon(10)).await.is_err(),
        "300 sampled for 50 inserted is 200 ahead"
    );
    let waiter = tokio::spawn({
        let l = Arc::clone(&l);
        async move { l.sample(10, soon(5_000)).await }
    });
    until("the sample waits", || l.state().samples_waiting == 1).await;
    assert!(!waiter.is_finished());
    l.insert(60).await;
    waiter.await.unwrap().unwrap();
    assert_eq!(l.state().samples_waiting, 0);
}

#[tokio::test]
async fn actors_ahead_wait_or_are_admitted_as_configured() {
    let wait = RateLimiterConfig {
        min_size: 10,
        samples_per_insert: 10.0,
        tolerance: 100.0,
        insert_policy: InsertPolicy::Wait,
    };
    let l = Arc::new(RateLimiter::new(wait));
    l.insert(50).await; // below min_size before: always admitted
    let insert = tokio::spawn({
        let l = Arc::clone(&l);
        async move { l.insert(50).await }
    });
    // 500 owed to the learner is more than 100 ahead: the insert waits, however long.
    until("the insert waits", || l.state().inserts_waiting == 1).await;
    for _ in 0..100 {
        tokio::task::yield_now().await;
    }
    assert!(!insert.is_finished() && l.state().inserted == 50);
    l.sample(450, soon(10)).await.unwrap();
    timeout(Duration::from_secs(5), insert)
        .await
        .unwrap()
        .unwrap();

    let admit = RateLimiter::new(RateLimiterConfig {
        insert_policy: InsertPolicy::Admit,
        ..wait
    });
    for _ in 0..100 {
        timeout(Duration::from_millis(100), admit.insert(50))
            .await
            .unwrap();
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn both_sides_progress_and_hold_the_ratio() {
    // Episodes of 50 transitions, batches of 256, the paper's ratio: neither a batch nor
    // an episode's worth of samples fits in the tolerance, and still nothing deadlocks.
    let config = RateLimiterConfig {
        min_size: 100,
        samples_per_insert: 204.8,
        tolerance: 1000.0,
        insert_policy: InsertPolicy::Wait,
    };
    let l = Arc::new(RateLimiter::new(config));
    let actors: Vec<_> = (0..4)
        .map(|_| {
            let l = Arc::clone(&l);
            tokio::spawn(async move {
                for _ in 0..50 {
                    l.insert(50).await;
                }
            })
        })
        .collect();
    // The learner samples until nothing more comes for a while (the actors are done).
    let learner = tokio::spawn({
        let l = Arc::clone(&l);
        async move {
            let mut batches = 0u64;
            while l.sample(256, soon(1_000)).await.is_ok() {
                batches += 1;
            }
            batches
        }
    });
    let all = async {
        for a in actors {
            a.await.unwrap();
        }
        learner.await.unwrap()
    };
    let batches = timeout(Duration::from_secs(60), all)
        .await
        .expect("no deadlock");
    let s = l.state();
    assert_eq!(s.inserted, 4 * 50 * 50);
    assert_eq!(s.sampled, 256 * batches);
    // The learner drew the paper's share of every insert, give or take the tolerance.
    let ahead = s.sampled as f64 - 204.8 * s.inserted as f64;
    assert!((0.0..1000.0 + 256.0).contains(&ahead), "{s:?}: {ahead}");
}
