//! The channel concatenation and split against a plain per-value implementation, on random shapes (odd sizes,
//! batch > 1, one to four inputs, planes of one value and planes of several copy chunks), on pools of one and
//! three threads.

use uwdepth_kernels::concat::{concat_channels, split_channels};

mod common;

use common::Lcg;

#[test]
fn concatenation_and_split_match_the_plain_index_map() {
    let mut rng = Lcg(17);
    let mut cases: Vec<(usize, usize, Vec<usize>)> = vec![(1, 1, vec![1]), (3, 1, vec![2, 5]), (2, 70_001, vec![1, 3])];
    for _ in 0..6 {
        let inputs = (0..1 + rng.below(4)).map(|_| 1 + rng.below(7)).collect();
        cases.push((1 + rng.below(3), 1 + rng.below(5000), inputs));
    }
    for threads in [1, 3] {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        for (batch, plane, channels) in &cases {
            let (batch, plane) = (*batch, *plane);
            let inputs: Vec<Vec<f32>> = channels.iter().map(|&c| rng.vec(batch * c * plane)).collect();
            let views: Vec<(&[f32], usize)> = inputs.iter().zip(channels).map(|(v, &c)| (v.as_slice(), c)).collect();
            let total: usize = channels.iter().sum();
            // out[n][offset_i + c][p] = input_i[n][c][p]
            let mut want = vec![0f32; batch * total * plane];
            for n in 0..batch {
                let mut offset = 0;
                for (values, &c_i) in inputs.iter().zip(channels) {
                    for c in 0..c_i {
                        for p in 0..plane {
                            want[(n * total + offset + c) * plane + p] = values[(n * c_i + c) * plane + p];
                        }
                    }
                    offset += c_i;
                }
            }
            let case = format!("{batch}x{channels:?}x{plane} on {threads} threads");
            let got = pool.install(|| concat_channels(&views, batch, plane)).unwrap();
            assert!(got == want, "{case}: concatenation differs");
            let split = pool.install(|| split_channels(&want, channels, batch, plane)).unwrap();
            assert!(split == inputs, "{case}: split differs");
        }
    }
}
