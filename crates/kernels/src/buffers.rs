//! Output buffers zeroed by every thread, and the buffers of finished layers recycled for the next outputs.
//!
//! `vec![0.0; len]` zeroes on the calling thread: glibc's `calloc` clears reused heap memory with one `memset`
//! (the binary keeps freed memory in the heap, see `uwdepth_core::malloc`). For the tens of megabytes of layer
//! outputs a forward pass allocates, that was a serial part of about 5 % of the time at two threads.
//!
//! Zeroing them at all took about 6 % of a one-thread forward pass: the kernels that write their whole output
//! take a buffer from [`for_overwrite`] instead, which reuses the buffers of inputs and intermediates that their
//! users gave back with [`recycle`] (at most 48 MB kept, also between passes; BENCHMARKS.md).

use std::sync::Mutex;

use rayon::prelude::*;

/// Below this many values a buffer is zeroed on the calling thread (splitting costs more than it saves).
const PARALLEL_MIN_VALUES: usize = 1 << 16;

/// `len` zeros, written by the threads of the current rayon pool.
pub fn zeroed(len: usize) -> Vec<f32> {
    if len < PARALLEL_MIN_VALUES {
        return vec![0.0; len];
    }
    let mut values = Vec::with_capacity(len);
    values.par_extend(rayon::iter::repeat_n(0.0f32, len));
    values
}

/// The most bytes [`recycle`] keeps for reuse, in all.
const RECYCLED_MAX_BYTES: usize = 48 << 20;
/// [`for_overwrite`] takes a kept buffer only if it is at most this many times the length asked for, so that
/// a small output (which may live long, as a skip) does not hold a large allocation.
const RECYCLED_MAX_WASTE: usize = 2;

/// Buffers of finished layers, kept for the next outputs ([`recycle`], [`for_overwrite`]).
static RECYCLED: Mutex<Vec<Vec<f32>>> = Mutex::new(Vec::new());

fn recycled() -> std::sync::MutexGuard<'static, Vec<Vec<f32>>> {
    // A panic while the lock was held leaves a list of whole buffers: still usable.
    RECYCLED.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Keeps `buffer` (the values of a layer's input or output nobody reads any more) for a later
/// [`for_overwrite`], unless the kept buffers would pass 48 MB (`RECYCLED_MAX_BYTES`); small ones are dropped.
pub fn recycle(buffer: Vec<f32>) {
    if buffer.capacity() < PARALLEL_MIN_VALUES {
        return;
    }
    let mut kept = recycled();
    let bytes: usize = kept.iter().map(|b| b.capacity() * std::mem::size_of::<f32>()).sum();
    if bytes + buffer.capacity() * std::mem::size_of::<f32>() <= RECYCLED_MAX_BYTES {
        kept.push(buffer);
    }
}

/// A buffer of `len` values for an output that its kernel writes in full: a [`recycle`]d one when one fits
/// (its values are stale, and only its part past its old length is zeroed), else a [`zeroed`] one. The kept
/// buffers that do not fit stay for later requests: the encoder asks for ever smaller outputs, and the
/// decoder's large ones come from the buffers the encoder's first layers gave back (freeing them at the first
/// miss zeroed 81 MB a forward instead of 17 MB, BENCHMARKS.md).
///
/// With debug assertions, a recycled buffer is filled with NaN instead, so that a kernel that leaves values
/// unwritten fails its tests.
pub fn for_overwrite(len: usize) -> Vec<f32> {
    if len < PARALLEL_MIN_VALUES {
        return vec![0.0; len];
    }
    let reused = {
        let mut kept = recycled();
        let fits = |b: &Vec<f32>| b.capacity() >= len && b.capacity() <= RECYCLED_MAX_WASTE * len;
        let best = kept.iter().enumerate().filter(|(_, b)| fits(b)).min_by_key(|(_, b)| b.capacity()).map(|(i, _)| i);
        best.map(|i| kept.swap_remove(i))
    };
    let Some(mut buffer) = reused else { return zeroed(len) };
    buffer.truncate(len);
    buffer.resize(len, 0.0);
    if cfg!(debug_assertions) {
        buffer.fill(f32::NAN);
    }
    buffer
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zeroed_gives_len_zeros_on_either_side_of_the_threshold() {
        for len in [0, 1, PARALLEL_MIN_VALUES - 1, PARALLEL_MIN_VALUES, 3 * PARALLEL_MIN_VALUES + 7] {
            let v = zeroed(len);
            assert_eq!(v.len(), len);
            assert!(v.iter().all(|&x| x == 0.0));
        }
    }

    #[test]
    fn recycled_buffers_are_reused_when_they_fit() {
        // The only test of this binary that recycles buffers.
        let len = 3 * PARALLEL_MIN_VALUES + 11;
        let buffer = vec![1.0f32; len];
        let at = buffer.as_ptr();
        recycle(buffer);
        // Small buffers are not pooled.
        recycle(vec![0.0; 10]);
        assert_eq!(for_overwrite(10), vec![0.0; 10]);
        let again = for_overwrite(len - 5);
        assert_eq!((again.as_ptr(), again.len()), (at, len - 5));
        // Debug builds poison the stale values.
        assert!(again.iter().all(|v| v.is_nan() == cfg!(debug_assertions)));
        // A buffer more than twice the length asked for is not taken: the new one is zeroed, and the kept one
        // stays for a later request it fits.
        recycle(again);
        let small = for_overwrite(len / 3);
        assert!(small.iter().all(|&v| v == 0.0));
        assert_ne!(small.as_ptr(), at);
        let reused = for_overwrite(len);
        assert_eq!(reused.as_ptr(), at);
        assert!(recycled().is_empty());
        // The kept buffers stay under their limit.
        for _ in 0..100 {
            recycle(vec![0.0; 1 << 20]);
        }
        let kept: usize = recycled().iter().map(Vec::capacity).sum();
        assert!(kept > 0 && kept * 4 <= RECYCLED_MAX_BYTES, "{kept}");
    }

    #[test]
    fn zeroed_works_on_a_pool_of_one_thread_and_of_three() {
        for threads in [1, 3] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let v = pool.install(|| zeroed(5 * PARALLEL_MIN_VALUES + 1));
            assert_eq!(v.len(), 5 * PARALLEL_MIN_VALUES + 1);
            assert!(v.iter().all(|&x| x == 0.0));
        }
    }
}
