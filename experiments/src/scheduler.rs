//! Ordered parallel execution on rayon.
//!
//! Work items are computed in waves on rayon's pool and handed to a fold strictly in item
//! order, so the fold sees the same sequence for any thread count and any scheduling. A
//! wave holds at most `window` results, and at most two waves are held (one being folded
//! while the next is computed), which bounds the memory of finished, unfolded items.

use rayon::prelude::*;

/// How many results a wave may hold: enough to keep every worker busy (8 per worker), but
/// no more than fit in `budget_bytes` at `item_bytes` each (never fewer than one per
/// worker).
pub fn window(workers: usize, item_bytes: usize, budget_bytes: usize) -> usize {
    let workers = workers.max(1);
    let by_memory = budget_bytes / item_bytes.max(1);
    by_memory.clamp(workers, 8 * workers)
}

/// Computes `work(i)` for `i in 0..n` in parallel, `window` at a time, and feeds each
/// result to `feed` in index order. While one wave is fed (on the calling thread), the next
/// one is computed, so the workers do not wait for the fold; at most two waves are held.
/// Stops at the first error, of `work` or of `feed`, in index order (items after it, in its
/// wave and the next, are computed but not fed).
pub fn run_ordered<T: Send, E: Send>(
    n: usize,
    window: usize,
    work: impl Fn(usize) -> Result<T, E> + Sync,
    feed: &mut dyn FnMut(T) -> Result<(), E>,
) -> Result<(), E> {
    let window = window.max(1);
    let work = &work;
    let wave = move |start: usize| -> Vec<Result<T, E>> {
        (start..(start + window).min(n)).into_par_iter().map(work).collect()
    };
    let mut current = wave(0);
    let mut start = 0;
    while start < n {
        let next_start = start + window;
        let mut next = Vec::new();
        let fed = rayon::in_place_scope(|scope| {
            if next_start < n {
                let next = &mut next;
                scope.spawn(move |_| *next = wave(next_start));
            }
            std::mem::take(&mut current).into_iter().try_for_each(|r| feed(r?))
        });
        fed?;
        current = next;
        start = next_start;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn results_are_fed_in_order_for_any_thread_count_and_window() {
        let expected: Vec<u64> = (0..97u64).map(|i| i * i).collect();
        for threads in [1, 2, 5] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            for w in [1, 3, 16, 200] {
                let mut got = Vec::new();
                pool.install(|| {
                    run_ordered(97, w, |i| Ok::<_, ()>(i as u64 * i as u64), &mut |x| {
                        got.push(x);
                        Ok(())
                    })
                })
                .unwrap();
                assert_eq!(got, expected, "threads {threads}, window {w}");
            }
        }
    }

    #[test]
    fn the_first_error_in_order_stops_the_fold() {
        let mut got = Vec::new();
        let r = run_ordered(50, 4, |i| if i == 9 || i == 30 { Err(i) } else { Ok(i) }, &mut |x| {
            got.push(x);
            Ok(())
        });
        assert_eq!(r, Err(9));
        assert_eq!(got, (0..9).collect::<Vec<_>>());
        let mut fed = 0;
        let r = run_ordered(50, 4, Ok::<usize, usize>, &mut |x| {
            if x == 5 {
                Err(100)
            } else {
                {
                    fed += 1;
                    Ok(())
                }
            }
        });
        assert_eq!((r, fed), (Err(100), 5));
    }

    #[test]
    fn the_window_is_bounded_by_memory_and_workers() {
        assert_eq!(window(2, 1, usize::MAX), 16);
        assert_eq!(window(2, 300 << 20, 512 << 20), 2);
        assert_eq!(window(4, 100 << 20, 512 << 20), 5);
        assert_eq!(window(0, 0, 0), 1);
    }
}
