//! `drive_global_pool`: the calling thread becomes worker 0 of rayon's global pool, once.
//! A test binary of its own, because the global pool can be built only once a process.
use rayon::prelude::*;

#[test]
fn the_calling_thread_becomes_worker_zero_of_the_global_pool_once() {
    assert_eq!(rayon::current_thread_index(), None, "not a worker before");
    // written before any other thread reads the environment: this is the binary's only test
    std::env::set_var("RAYON_NUM_THREADS", "3");
    assert!(odip_agent::drive_global_pool(), "the pool was not built yet");
    assert_eq!(rayon::current_thread_index(), Some(0));
    assert_eq!(rayon::current_num_threads(), 3, "the calling thread counts as one of the three");
    // work still spreads over the other workers, and comes back in order
    let items: Vec<(usize, Option<usize>)> = (0..10_000usize).into_par_iter().with_min_len(16).map(|i| (i * i, rayon::current_thread_index())).collect();
    assert!(items.iter().enumerate().all(|(i, (sq, _))| *sq == i * i));
    assert!(items.iter().all(|(_, t)| t.is_some_and(|t| t < 3)), "every item ran on a worker of the pool");
    assert!(!odip_agent::drive_global_pool(), "a second call leaves the built pool alone");
    assert_eq!(rayon::current_thread_index(), Some(0));
}
