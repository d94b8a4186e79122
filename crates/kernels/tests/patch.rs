//! The patch embedding against a plain strided convolution in f64, on random shapes: sizes that are not whole
//! patches, batch > 1, channel counts below, at and above one im2col block, the model's 48x240x320, 16x16
//! patches in rows of more than 32 (the transposed split's blocks of 16 and the rest); and
//! the same values on 1 and 3 threads as on the default pool.

use uwdepth_kernels::patch::PatchEmbed;

mod common;

use common::Lcg;

#[test]
fn patch_embedding_matches_the_strided_convolution() {
    let mut rng = Lcg(23);
    // (batch, c_in, c_out, patch, h, w)
    for (batch, c_in, c_out, p, h, w) in [
        (1, 1, 1, 1, 1, 1),
        (2, 3, 5, 4, 9, 13),
        (1, 7, 9, 2, 6, 10),
        (1, 48, 48, 16, 240, 320),
        (2, 20, 3, 8, 17, 40),
        (2, 2, 3, 16, 35, 530),
    ] {
        let weight = rng.scaled(c_out * c_in * p * p, 0.1);
        let bias = rng.scaled(c_out, 0.5);
        let x = rng.scaled(batch * c_in * h * w, 2.0);
        let conv = PatchEmbed::new(c_in, c_out, p, &weight, &bias).unwrap();
        let got = conv.forward(&x, batch, h, w).unwrap();
        // The patch rows are split into one band per thread: any split gives the same values.
        for threads in [1, 3] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let again = pool.install(|| conv.forward(&x, batch, h, w)).unwrap();
            assert!(again == got, "{batch}x{c_in}x{h}x{w}, {p}x{p}: {threads} threads differ from the pool's");
        }
        let (ph, pw) = (h / p, w / p);
        assert_eq!(got.len(), batch * c_out * ph * pw);
        let mut worst = 0f64;
        for n in 0..batch {
            for o in 0..c_out {
                for py in 0..ph {
                    for px in 0..pw {
                        let (mut want, mut magnitude) = (f64::from(bias[o]), f64::from(bias[o].abs()));
                        for c in 0..c_in {
                            for ky in 0..p {
                                for kx in 0..p {
                                    let wv = weight[((o * c_in + c) * p + ky) * p + kx];
                                    let xv = x[((n * c_in + c) * h + p * py + ky) * w + p * px + kx];
                                    want += f64::from(wv) * f64::from(xv);
                                    magnitude += f64::from((wv * xv).abs());
                                }
                            }
                        }
                        // Relative to the sum of |terms|: f32 sums of up to 12288 products.
                        let d = (f64::from(got[((n * c_out + o) * ph + py) * pw + px]) - want).abs() / magnitude;
                        worst = if d.is_nan() { f64::NAN } else { worst.max(d) };
                    }
                }
            }
        }
        assert!(worst <= 4.0 * f64::from(f32::EPSILON), "{batch}x{c_in}x{h}x{w}, {p}x{p} -> {c_out}: {worst:e}");
        eprintln!("{batch}x{c_in}x{h}x{w}, {p}x{p} -> {c_out}: max |diff| / Σ|terms| {worst:e}");
    }
    assert!(PatchEmbed::new(2, 2, 4, &[0.0; 10], &[0.0; 2]).is_err());
    let conv = PatchEmbed::new(1, 1, 4, &[0.0; 16], &[0.0]).unwrap();
    assert!(conv.forward(&[0.0; 9], 1, 3, 3).is_err(), "no whole patch");
}
