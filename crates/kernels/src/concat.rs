//! Channel concatenation of NCHW tensors and its inverse, copied by every thread. burn's `cat` copies on the
//! calling thread: in a two-thread training step the decoder's `cat([resize(x), skip, resize(prior)])` was the
//! largest serial part (about 110 ms a step).

use rayon::prelude::*;

use crate::KernelError;

/// Values per parallel copy.
const COPY_CHUNK: usize = 1 << 15;

/// Copies each source into its destination, both split into chunks of [`COPY_CHUNK`] values, in parallel.
fn copy_pairs(pairs: Vec<(&mut [f32], &[f32])>) {
    pairs.into_par_iter().for_each(|(dst, src)| {
        dst.par_chunks_mut(COPY_CHUNK).zip(src.par_chunks(COPY_CHUNK)).for_each(|(d, s)| d.copy_from_slice(s));
    });
}

/// `[N, Σ C_i, plane]` from `inputs` `(values [N, C_i, plane], C_i)`.
pub fn concat_channels(inputs: &[(&[f32], usize)], batch: usize, plane: usize) -> Result<Vec<f32>, KernelError> {
    for (i, &(values, channels)) in inputs.iter().enumerate() {
        if values.len() != batch * channels * plane {
            return Err(KernelError::Shape(format!(
                "concatenation: input {i} has {} values, expected {batch}x{channels}x{plane}",
                values.len()
            )));
        }
    }
    let total: usize = inputs.iter().map(|&(_, c)| c).sum();
    let mut out = crate::buffers::zeroed(batch * total * plane);
    let mut pairs = Vec::with_capacity(batch * inputs.len());
    let mut rest = out.as_mut_slice();
    for image in 0..batch {
        for &(values, channels) in inputs {
            let (dst, tail) = rest.split_at_mut(channels * plane);
            pairs.push((dst, &values[image * channels * plane..][..channels * plane]));
            rest = tail;
        }
    }
    copy_pairs(pairs);
    Ok(out)
}

/// The inverse of [`concat_channels`]: `values` `[N, Σ C_i, plane]` → one `[N, C_i, plane]` per `channels[i]`.
pub fn split_channels(
    values: &[f32],
    channels: &[usize],
    batch: usize,
    plane: usize,
) -> Result<Vec<Vec<f32>>, KernelError> {
    let total: usize = channels.iter().sum();
    if values.len() != batch * total * plane {
        return Err(KernelError::Shape(format!(
            "channel split: {} values, expected {batch}x{total}x{plane}",
            values.len()
        )));
    }
    let mut outs: Vec<Vec<f32>> = channels.iter().map(|&c| crate::buffers::zeroed(batch * c * plane)).collect();
    let mut pairs = Vec::with_capacity(batch * channels.len());
    let mut dests: Vec<&mut [f32]> = outs.iter_mut().map(Vec::as_mut_slice).collect();
    let mut offset = 0;
    for _ in 0..batch {
        for (dest, &c) in dests.iter_mut().zip(channels) {
            let (dst, tail) = std::mem::take(dest).split_at_mut(c * plane);
            pairs.push((dst, &values[offset..][..c * plane]));
            *dest = tail;
            offset += c * plane;
        }
    }
    copy_pairs(pairs);
    Ok(outs)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn concat_then_split_round_trips_and_orders_the_channels() {
        // Two images; inputs of 3, 1 and 2 channels; planes large enough for several copy chunks.
        let (batch, plane) = (2, 40_000);
        let sizes = [3, 1, 2];
        let inputs: Vec<Vec<f32>> = sizes
            .iter()
            .enumerate()
            .map(|(i, &c)| (0..batch * c * plane).map(|v| (i * 10_000_000 + v) as f32).collect())
            .collect();
        let views: Vec<(&[f32], usize)> = inputs.iter().zip(sizes).map(|(v, c)| (v.as_slice(), c)).collect();
        let cat = concat_channels(&views, batch, plane).unwrap();
        assert_eq!(cat.len(), batch * 6 * plane);
        // Image 1, channel 3 of the concatenation is input 1's only channel of image 1.
        let channel = |n: usize, c: usize| &cat[(n * 6 + c) * plane..][..plane];
        assert_eq!(channel(1, 3), &inputs[1][plane..2 * plane]);
        assert_eq!(channel(0, 5), &inputs[2][plane..2 * plane]);
        assert_eq!(split_channels(&cat, &sizes, batch, plane).unwrap(), inputs);
    }

    #[test]
    fn wrong_sizes_are_errors() {
        assert!(concat_channels(&[(&[0.0; 5], 1)], 1, 4).is_err());
        assert!(split_channels(&[0.0; 7], &[1, 1], 1, 4).is_err());
        assert!(concat_channels(&[], 2, 3).unwrap().is_empty());
    }
}
