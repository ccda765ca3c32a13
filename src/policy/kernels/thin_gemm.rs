//! Products of a few rows with a constant matrix, `y = relu?(x · W + b)`, for the frozen
//! linear layers of inference (the encoder's 20–30 tokens, the decoder's 100 queries, the
//! image projection).
//!
//! At these shapes (m ≈ 26 rows against a 512 × 3200 weight) the general gemm reaches about
//! half of what the machine does, because every weight is used only m times (`cargo bench
//! --bench policy -- thin_linear` compares the two). Here the weight is packed once, at load,
//! into panels (`k × 32` on AVX-512, `k × 16` on AVX2, row after row). The AVX-512 kernel
//! keeps up to 12 rows × 32 columns of the result in 24 registers while it streams a panel:
//! each weight vector loaded feeds 12 rows. The AVX2 + FMA kernel (16 registers) keeps up to
//! 6 rows × 16 columns in 12. Its panels are 16 columns wide so that a depth slice of one is
//! contiguous: read as every other cache line of 32-column panels, a slice filled all the
//! ways of half of L1's sets and was evicted by the input rows (`26 × 512 · 512 × 3200` ran
//! slower than gemm on a Zen 3). Both start the accumulators from the bias, add the products
//! in the same order with the same fused multiply-adds (so their results are bit-identical)
//! and apply the ReLU before the store, so there is no second pass over the output. Without
//! AVX2 + FMA [`PackedLinear::new`] returns `None`. [`FrozenLinear`], the graph node of a
//! frozen layer, takes larger inputs (and every input on such CPUs) through gemm onto the
//! bias.

use std::sync::Arc;

use candle_core::{CpuStorage, CustomOp1, Error, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

use super::cpu_f32::{storage_slice, with_tensor};
use super::gemm::{gemm_acc, parallelism};
use super::simd::{self, Level};

/// Columns per panel of the AVX-512 kernel: two vectors.
const NR: usize = 32;

/// Columns per panel of the AVX2 kernel: two vectors.
const NR_AVX2: usize = 16;

/// Depth of one pass over a panel: 256 rows of it (32 KiB at 32 columns, 16 KiB at 16) stay
/// in L1 while every row block of the input goes through them.
const KC: usize = 256;

/// Inputs with more rows than this go through the general gemm. The decoder's 100 queries
/// are under it: at dim 512 that step was 4–5 % faster than with gemm for them.
pub const MAX_ROWS: usize = 128;

/// Work (m·k·n multiply-adds) below which one thread does the whole product.
const PARALLEL_FROM: usize = 1 << 20;

/// A constant `(k, n)` matrix and its bias, packed for [`PackedLinear::forward`].
#[derive(Debug)]
pub struct PackedLinear {
    k: usize,
    n: usize,
    /// The kernel the panels are packed for: AVX-512 or AVX2.
    level: Level,
    /// Panel `j` holds columns `nr·j ..` of every row, `k × nr` row-major, zero past `n`
    /// (`nr` = [`NR`] or [`NR_AVX2`], after `level`).
    panels: Vec<f32>,
    /// The bias, zero-padded to whole panels.
    bias: Vec<f32>,
}

impl PackedLinear {
    /// Packs `w_t`, `(k, n)` row-major (the transposed torch weight), and `bias` (`n`).
    /// `None` when this CPU has neither AVX-512 nor AVX2 + FMA.
    pub fn new(w_t: &[f32], k: usize, n: usize, bias: &[f32]) -> Option<PackedLinear> {
        match simd::detected() {
            Level::Baseline => None,
            level => Some(Self::pack(w_t, k, n, bias, level)),
        }
    }

    /// Packs for `level`'s kernel (AVX-512 or AVX2), which the CPU must have.
    fn pack(w_t: &[f32], k: usize, n: usize, bias: &[f32], level: Level) -> PackedLinear {
        assert_eq!(w_t.len(), k * n, "packed linear: weight is not (k, n)");
        assert_eq!(bias.len(), n, "packed linear: bias is not (n)");
        assert!(level >= Level::Avx2 && level <= simd::detected());
        let nr = Self::width(level);
        let np = n.div_ceil(nr);
        let mut panels = vec![0f32; np * k * nr];
        for (j, panel) in panels.chunks_exact_mut(k * nr).enumerate() {
            let c0 = j * nr;
            let cols = (n - c0).min(nr);
            for (row, dst) in w_t.chunks_exact(n).zip(panel.chunks_exact_mut(nr)) {
                dst[..cols].copy_from_slice(&row[c0..c0 + cols]);
            }
        }
        let mut padded = bias.to_vec();
        padded.resize(np * nr, 0.0);
        PackedLinear {
            k,
            n,
            level,
            panels,
            bias: padded,
        }
    }

    fn width(level: Level) -> usize {
        if level >= Level::Avx512 {
            NR
        } else {
            NR_AVX2
        }
    }

    /// `relu?(x · W + b)` for `x` `(m, k)` row-major → `(m, n)` row-major.
    pub fn forward(&self, x: &[f32], m: usize, relu: bool) -> Vec<f32> {
        let mut out = vec![0f32; m * self.n];
        self.forward_into(x, m, &mut out, relu, self.worth_sharing(m));
        out
    }

    /// Whether a product with `m` rows is worth sharing out over this pool's threads.
    pub fn worth_sharing(&self, m: usize) -> bool {
        super::cpu_f32::threads() > 1 && m * self.k * self.n >= PARALLEL_FROM
    }

    /// `out = relu?(x · W + b)`, `x` `(m, k)` and `out` `(m, n)` row-major; with `shared` the
    /// panels are shared out over the rayon pool, otherwise this thread computes them all.
    pub fn forward_into(&self, x: &[f32], m: usize, out: &mut [f32], relu: bool, shared: bool) {
        assert_eq!(x.len(), m * self.k, "packed linear: input is not (m, k)");
        assert_eq!(out.len(), m * self.n, "packed linear: output is not (m, n)");
        let np = self.n.div_ceil(Self::width(self.level));
        let dst = OutPtr(out.as_mut_ptr());
        let panel = |j: usize| {
            // SAFETY: the CPU has `self.level` (checked in `pack`); x holds m·k elements and
            // out m·n; panel j writes only its own columns (masked at n) of each row, so
            // panels never write the same element.
            #[cfg(target_arch = "x86_64")]
            unsafe {
                self.panel(j, x, m, relu, dst)
            }
            #[cfg(not(target_arch = "x86_64"))]
            unreachable!(
                "packed linear layers exist only on x86-64 ({j}, {relu}, {:p})",
                dst.0
            )
        };
        if shared {
            (0..np).into_par_iter().for_each(panel);
        } else {
            (0..np).for_each(panel);
        }
    }

    /// The depth `k` and width `n` of the packed matrix.
    pub fn dims(&self) -> (usize, usize) {
        (self.k, self.n)
    }

    /// Panel `j`: every depth slice against the input's rows, in the row blocks of the
    /// kernel the panels are packed for.
    ///
    /// # Safety
    /// The CPU has `self.level`; `x` is `(m, k)`, `out` points at `(m, n)`.
    #[cfg(target_arch = "x86_64")]
    unsafe fn panel(&self, j: usize, x: &[f32], m: usize, relu: bool, out: OutPtr) {
        let (k, n, nr) = (self.k, self.n, Self::width(self.level));
        let wide = self.level >= Level::Avx512;
        for k0 in (0..k).step_by(KC) {
            let block = Block {
                x: x.as_ptr().add(k0),
                rs: k,
                w: self.panels.as_ptr().add((j * k + k0) * nr),
                depth: (k - k0).min(KC),
                bias: self.bias.as_ptr().add(j * nr),
                first: k0 == 0,
                relu: relu && k0 + KC >= k,
                out: out.0.add(j * nr),
                ldo: n,
                cols: (n - j * nr).min(nr),
            };
            let mut r = 0;
            while r < m {
                let b = block.at_row(r);
                r += match (wide, m - r) {
                    (true, 12..) => rows::<12>(&b),
                    (true, 8..) => rows::<8>(&b),
                    (true, 4..) => rows::<4>(&b),
                    (true, 2..) => rows::<2>(&b),
                    (true, _) => rows::<1>(&b),
                    (false, 6..) => rows_avx2::<6>(&b),
                    (false, 4..) => rows_avx2::<4>(&b),
                    (false, 2..) => rows_avx2::<2>(&b),
                    (false, _) => rows_avx2::<1>(&b),
                };
            }
        }
    }
}

/// The output pointer, shared by the panels of one product (they write disjoint columns).
#[derive(Clone, Copy)]
struct OutPtr(*mut f32);
// SAFETY: see `PackedLinear::forward`: every panel writes its own columns.
unsafe impl Send for OutPtr {}
unsafe impl Sync for OutPtr {}

/// One `depth`-deep slice of one panel against rows of the input.
#[derive(Clone, Copy)]
struct Block {
    x: *const f32,
    /// Stride of the input's rows.
    rs: usize,
    w: *const f32,
    depth: usize,
    bias: *const f32,
    /// The first slice starts from the bias, later ones from the partial sums in `out`.
    first: bool,
    /// Apply the ReLU at the store (the last slice only).
    relu: bool,
    out: *mut f32,
    ldo: usize,
    /// How many of the panel's columns are real (1 to its width); the rest are padding.
    cols: usize,
}

impl Block {
    /// # Safety
    /// `r` must be a row of the input.
    unsafe fn at_row(&self, r: usize) -> Block {
        Block {
            x: self.x.add(r * self.rs),
            out: self.out.add(r * self.ldo),
            ..*self
        }
    }
}

/// `MR` rows × 32 columns of the product; returns `MR`.
///
/// # Safety
/// AVX-512F; `b` describes `MR` valid rows of input and output.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn rows<const MR: usize>(b: &Block) -> usize {
    use std::arch::x86_64::*;
    let mask = if b.cols == NR {
        u32::MAX
    } else {
        (1u32 << b.cols) - 1
    };
    let (lo, hi) = (mask as u16, (mask >> 16) as u16);
    let mut acc0 = [_mm512_setzero_ps(); MR];
    let mut acc1 = [_mm512_setzero_ps(); MR];
    for r in 0..MR {
        let (s0, s1) = if b.first {
            (b.bias, b.bias.add(16))
        } else {
            (
                b.out.add(r * b.ldo) as *const f32,
                b.out.add(r * b.ldo + 16) as *const f32,
            )
        };
        acc0[r] = _mm512_maskz_loadu_ps(lo, s0);
        acc1[r] = _mm512_maskz_loadu_ps(hi, s1);
    }
    for kk in 0..b.depth {
        let w0 = _mm512_loadu_ps(b.w.add(kk * NR));
        let w1 = _mm512_loadu_ps(b.w.add(kk * NR + 16));
        for r in 0..MR {
            let x = _mm512_set1_ps(*b.x.add(r * b.rs + kk));
            acc0[r] = _mm512_fmadd_ps(x, w0, acc0[r]);
            acc1[r] = _mm512_fmadd_ps(x, w1, acc1[r]);
        }
    }
    let zero = _mm512_setzero_ps();
    for r in 0..MR {
        let (mut v0, mut v1) = (acc0[r], acc1[r]);
        if b.relu {
            v0 = _mm512_max_ps(v0, zero);
            v1 = _mm512_max_ps(v1, zero);
        }
        _mm512_mask_storeu_ps(b.out.add(r * b.ldo), lo, v0);
        _mm512_mask_storeu_ps(b.out.add(r * b.ldo + 16), hi, v1);
    }
    MR
}

/// `MR` rows × the 16 columns of one panel (`b.cols` of them real); returns `MR`. The bias is
/// padded to whole panels, so it is always read whole; the output is read and written only in
/// its real columns.
///
/// # Safety
/// AVX2 and FMA; `b` describes `MR` valid rows of input and output.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn rows_avx2<const MR: usize>(b: &Block) -> usize {
    use std::arch::x86_64::*;
    let cols = b.cols as i32;
    let full = b.cols == NR_AVX2;
    let lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    let m0 = _mm256_cmpgt_epi32(_mm256_set1_epi32(cols), lane);
    let m1 = _mm256_cmpgt_epi32(_mm256_set1_epi32(cols - 8), lane);
    let mut acc0 = [_mm256_setzero_ps(); MR];
    let mut acc1 = [_mm256_setzero_ps(); MR];
    for r in 0..MR {
        if b.first {
            acc0[r] = _mm256_loadu_ps(b.bias);
            acc1[r] = _mm256_loadu_ps(b.bias.add(8));
        } else {
            let o = b.out.add(r * b.ldo) as *const f32;
            if full {
                acc0[r] = _mm256_loadu_ps(o);
                acc1[r] = _mm256_loadu_ps(o.add(8));
            } else {
                acc0[r] = _mm256_maskload_ps(o, m0);
                acc1[r] = _mm256_maskload_ps(o.add(8), m1);
            }
        }
    }
    for kk in 0..b.depth {
        let w0 = _mm256_loadu_ps(b.w.add(kk * NR_AVX2));
        let w1 = _mm256_loadu_ps(b.w.add(kk * NR_AVX2 + 8));
        for r in 0..MR {
            let x = _mm256_broadcast_ss(&*b.x.add(r * b.rs + kk));
            acc0[r] = _mm256_fmadd_ps(x, w0, acc0[r]);
            acc1[r] = _mm256_fmadd_ps(x, w1, acc1[r]);
        }
    }
    let zero = _mm256_setzero_ps();
    for r in 0..MR {
        let (mut v0, mut v1) = (acc0[r], acc1[r]);
        if b.relu {
            v0 = _mm256_max_ps(v0, zero);
            v1 = _mm256_max_ps(v1, zero);
        }
        let o = b.out.add(r * b.ldo);
        if full {
            _mm256_storeu_ps(o, v0);
            _mm256_storeu_ps(o.add(8), v1);
        } else {
            _mm256_maskstore_ps(o, m0, v0);
            _mm256_maskstore_ps(o.add(8), m1, v1);
        }
    }
    MR
}

/// `relu?(x · W + b)` of a frozen linear layer as one graph node. Forward: up to
/// [`MAX_ROWS`] rows the packed kernel (on CPUs with AVX-512 or AVX2 + FMA); otherwise gemm
/// accumulates onto the bias written into the output, and the ReLU runs in place, so the bias
/// and the activation take no extra tensor passes (602 encoder tokens at LeRobot's default).
/// The backward (a saliency map through a frozen model) is `dy · Wᵀ`, masked by the ReLU.
pub struct FrozenLinear {
    /// The packed weight and bias, where the CPU has AVX-512 or AVX2 + FMA.
    pub packed: Option<Arc<PackedLinear>>,
    /// The weight `(k, n)`, contiguous: gemm's right-hand side.
    pub weight_t: Tensor,
    /// `(n)`.
    pub bias: Tensor,
    pub relu: bool,
}

impl CustomOp1 for FrozenLinear {
    fn name(&self) -> &'static str {
        "frozen-linear"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = storage_slice(storage, layout, self.name())?;
        let (m, k) = layout.shape().dims2()?;
        let (wk, n) = self.weight_t.dims2()?;
        if k != wk {
            return Err(Error::Msg(format!(
                "frozen-linear: input has {k} features, the weight takes {wk}"
            )));
        }
        if let Some(p) = self.packed.as_ref().filter(|_| m <= MAX_ROWS) {
            let y = p.forward(x, m, self.relu);
            return Ok((CpuStorage::F32(y), Shape::from((m, n))));
        }
        let mut y = with_tensor(&self.bias, self.name(), |b| Ok(b.repeat(m)))?;
        with_tensor(&self.weight_t, self.name(), |wt| {
            // SAFETY: y is (m, n) row-major, x (m, k) row-major, wt (k, n) row-major.
            unsafe { gemm_acc(&mut y, n, x, wt, m, n, k, n, parallelism()) };
            Ok(())
        })?;
        if self.relu {
            y.iter_mut().for_each(|v| *v = v.max(0.0));
        }
        Ok((CpuStorage::F32(y), Shape::from((m, n))))
    }

    fn bwd(&self, _arg: &Tensor, res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        let g = if self.relu {
            (grad_res * res.gt(0f32)?.to_dtype(grad_res.dtype())?)?
        } else {
            grad_res.clone()
        };
        Ok(Some(g.matmul(&self.weight_t.t()?)?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};
    use rand::{Rng, SeedableRng};
    use rand_pcg::Pcg64Mcg;

    fn random(n: usize, rng: &mut Pcg64Mcg) -> Vec<f32> {
        (0..n).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect()
    }

    /// The product in f64, row by row.
    fn reference(x: &[f32], w_t: &[f32], b: &[f32], m: usize, k: usize, relu: bool) -> Vec<f32> {
        let n = b.len();
        let mut y = vec![0f32; m * n];
        for i in 0..m {
            for j in 0..n {
                let mut s = b[j] as f64;
                for t in 0..k {
                    s += x[i * k + t] as f64 * w_t[t * n + j] as f64;
                }
                y[i * n + j] = if relu { s.max(0.0) as f32 } else { s as f32 };
            }
        }
        y
    }

    /// Both kernels against an f64 reference, and against each other bit for bit (the same
    /// fused multiply-adds in the same order).
    #[test]
    fn every_row_tail_column_tail_and_depth_slice_matches_the_reference() {
        let level = simd::detected();
        assert_eq!(
            PackedLinear::new(&[0.0], 1, 1, &[0.0]).is_some(),
            level >= Level::Avx2
        );
        if level < Level::Avx2 {
            eprintln!("neither AVX-512 nor AVX2 + FMA on this CPU: no packed kernel to test");
            return;
        }
        let levels: &[Level] = if level >= Level::Avx512 {
            &[Level::Avx512, Level::Avx2]
        } else {
            &[Level::Avx2]
        };
        let mut rng = Pcg64Mcg::seed_from_u64(7);
        // rows 1..=27 take every block size (12, 8, 4, 2, 1 and 6, 4, 2, 1); n = 45 leaves a
        // 13-column panel at both widths, n = 24 one of 24 or 8, n = 1 a single column;
        // k = 600 is three depth slices, the last one partial.
        for &(k, n) in &[(600usize, 45usize), (32, 96), (7, 32), (256, 1), (300, 24)] {
            let w = random(k * n, &mut rng);
            let b = random(n, &mut rng);
            let packs: Vec<PackedLinear> = levels
                .iter()
                .map(|&l| PackedLinear::pack(&w, k, n, &b, l))
                .collect();
            for m in 1..=27 {
                let x = random(m * k, &mut rng);
                for relu in [false, true] {
                    let want = reference(&x, &w, &b, m, k, relu);
                    let runs: Vec<Vec<f32>> =
                        packs.iter().map(|p| p.forward(&x, m, relu)).collect();
                    for (got, l) in runs.iter().zip(levels) {
                        let err = got
                            .iter()
                            .zip(&want)
                            .map(|(a, b)| (a - b).abs())
                            .fold(0f32, f32::max);
                        assert!(err < 1e-4, "{l:?} k {k} n {n} m {m} relu {relu}: |Δ| {err}");
                        if relu {
                            assert!(got.iter().all(|v| *v >= 0.0));
                        }
                        let same = got
                            .iter()
                            .zip(&runs[0])
                            .all(|(a, b)| a.to_bits() == b.to_bits());
                        assert!(
                            same,
                            "{l:?} differs from {:?}: k {k} n {n} m {m}",
                            levels[0]
                        );
                    }
                }
            }
        }
    }

    /// The graph node against the composed ops, forward and input gradient, with and without
    /// the ReLU, on both of its paths: the packed kernel (few rows) and gemm onto the bias
    /// (more than [`MAX_ROWS`] rows, and every row count without a packed weight).
    #[test]
    fn the_graph_node_has_the_linear_gradient_masked_by_the_relu() -> Result<()> {
        let dev = Device::Cpu;
        let mut rng = Pcg64Mcg::seed_from_u64(3);
        let (k, n) = (40, 37);
        let w = Tensor::from_vec(random(n * k, &mut rng), (n, k), &dev)?;
        let b = Tensor::from_vec(random(n, &mut rng), n, &dev)?;
        let w_t = w.t()?.contiguous()?;
        let packed =
            PackedLinear::new(&w_t.flatten_all()?.to_vec1()?, k, n, &b.to_vec1()?).map(Arc::new);
        for (m, packed) in [(5, packed.clone()), (MAX_ROWS + 3, packed), (5, None)] {
            let x = Var::from_tensor(&Tensor::from_vec(random(m * k, &mut rng), (m, k), &dev)?)?;
            let weights = Tensor::from_vec(random(m * n, &mut rng), (m, n), &dev)?;
            for relu in [false, true] {
                let op = || FrozenLinear {
                    packed: packed.clone(),
                    weight_t: w_t.clone(),
                    bias: b.clone(),
                    relu,
                };
                let y = x.as_tensor().apply_op1_no_bwd(&op())?;
                let composed = x.as_tensor().matmul(&w.t()?)?.broadcast_add(&b)?;
                let composed = if relu { composed.relu()? } else { composed };
                let dy = (&y - &composed)?.abs()?.max_all()?.to_scalar::<f32>()?;
                assert!(dy < 1e-5, "{m} rows, relu {relu}: forward |Δ| {dy}");
                let ours = (x.as_tensor().apply_op1(op())? * &weights)?
                    .sum_all()?
                    .backward()?;
                let theirs = (composed * &weights)?.sum_all()?.backward()?;
                let (g1, g2) = (ours.get(&x).unwrap(), theirs.get(&x).unwrap());
                let dg = (g1 - g2)?.abs()?.max_all()?.to_scalar::<f32>()?;
                assert!(dg < 1e-5, "{m} rows, relu {relu}: gradient |Δ| {dg}");
            }
        }
        Ok(())
    }
}
