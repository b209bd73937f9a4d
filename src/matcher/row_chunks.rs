//! The matcher's parallelism: a buffer split into chunks of rows, one scoped thread per chunk.

/// `work(chunk_index, chunk)` on each of `out`'s chunks of `chunk_len` elements (the last may be
/// shorter), one scoped thread per chunk; a single chunk runs on the calling thread, which starts
/// no thread and keeps the time with its caller (`replay --realtime` reports CPU time by thread).
pub fn map_chunks<T: Send, R: Send>(
    out: &mut [T],
    chunk_len: usize,
    work: impl Fn(usize, &mut [T]) -> R + Sync,
) -> Vec<R> {
    let chunk_len = chunk_len.max(1);
    if out.len() <= chunk_len {
        return vec![work(0, out)];
    }
    std::thread::scope(|s| {
        let work = &work;
        let workers: Vec<_> =
            out.chunks_mut(chunk_len).enumerate().map(|(i, chunk)| s.spawn(move || work(i, chunk))).collect();
        workers.into_iter().map(|w| w.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic))).collect()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_chunk_is_worked_once_with_its_index_on_threads_or_inline() {
        for (len, chunk) in [(10, 3), (9, 3), (5, 5), (5, 8), (1, 1), (4, 0)] {
            let mut v = vec![0usize; len];
            let caller = std::thread::current().id();
            let ran: Vec<(usize, bool)> = map_chunks(&mut v, chunk, |i, c| {
                c.iter_mut().for_each(|x| *x += i + 1);
                (c.len(), std::thread::current().id() == caller)
            });
            let chunk = chunk.max(1);
            assert_eq!(ran.iter().map(|r| r.0).sum::<usize>(), len, "{len} in chunks of {chunk}");
            assert_eq!(v, (0..len).map(|j| j / chunk + 1).collect::<Vec<_>>(), "{len} in chunks of {chunk}");
            let one = len <= chunk;
            assert!(ran.iter().all(|r| r.1 == one), "inline only for a single chunk: {len}, {chunk}: {ran:?}");
        }
    }

    #[test]
    fn an_empty_buffer_is_one_empty_chunk() {
        assert_eq!(map_chunks(&mut [0u8; 0], 4, |i, c| (i, c.len())), vec![(0, 0)]);
    }
}
