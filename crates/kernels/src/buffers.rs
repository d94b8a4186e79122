//! Output buffers zeroed by every thread.
//!
//! `vec![0.0; len]` zeroes on the calling thread: glibc's `calloc` clears reused heap memory with one `memset`
//! (the binary keeps freed memory in the heap, see `uwdepth_core::malloc`). For the tens of megabytes of layer
//! outputs a forward pass allocates, that was a serial part of about 5 % of the time at two threads.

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
    fn zeroed_works_on_a_pool_of_one_thread_and_of_three() {
        for threads in [1, 3] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let v = pool.install(|| zeroed(5 * PARALLEL_MIN_VALUES + 1));
            assert_eq!(v.len(), 5 * PARALLEL_MIN_VALUES + 1);
            assert!(v.iter().all(|&x| x == 0.0));
        }
    }
}
