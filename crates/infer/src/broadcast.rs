//! The arithmetic of [`crate::conv::PlaneConv`]: a convolution as tiles of `N` output pixels ×
//! `V` vectors of [`LANES`] output channels, every tap's input value broadcast from a
//! channel-last image whose zero padding is in place.
//!
//! A tile keeps its `N·V` accumulators in vector registers. Per tap it loads the tile's `V`
//! weight vectors once and broadcasts one input value per pixel: `V + N` loads for `N·V` fused
//! multiply-adds (2 vectors × 6 pixels: 8 loads for 12), and the image is never gathered into
//! panels. A tile of a channel-last output is stored as `N` runs of `V` whole vectors.
//!
//! The tile shapes are the fastest ones measured on one core of the AMD EPYC (Zen 2, AVX2)
//! this was built on, in a micro-benchmark with the operands in the first-level cache: 12
//! independent multiply-adds with no load run at 6.2–6.3 G a second, the 2 × 6 tile at
//! 5.4–6.0 G; a 3 × 4 tile (3 + 4 loads for 12) needs all 16 AVX2 registers and the compiler
//! spills one (2.5 G). An odd vector count takes one block of 3 vectors × 3 pixels (13
//! registers; in place it ran conv 24 → 36 about 20 % faster than a block of 1 vector × 8 or
//! 10 pixels, whose pixel offsets crowd the general registers). Each tile is one call, out of
//! line, so that the loop over tiles keeps its few induction variables in registers.
//!
//! Every output is one chain of fused multiply-adds from zero in the weights' tap order, then
//! the bias and the element-wise steps in order, each rounded once: the values tract's own
//! matrix kernels give for the same convolution.

/// f32 lanes in one vector of output channels.
pub const LANES: usize = 8;

/// Pixels of the widest tile: a table of pixel offsets holds this many past the last pixel.
pub const MAX_TILE: usize = 8;

/// Pixels computed for every block of channels before the next ones (a whole number of tiles
/// of every width: 3, 6 and 8).
const CHUNK: usize = 48;

/// One vector of output channels.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C, align(32))]
pub struct Lanes(pub [f32; LANES]);

/// What an element-wise step after the sum does with its channel's value `v`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum StepKind {
    /// `y + v`.
    Add,
    /// `max(y, v)`.
    Max,
    /// `y · v`.
    Mul,
}

/// Output channels `c0 .. c0 + 8·v` of a [`Kernel`] (channels past the last are zero weights).
#[derive(Debug, Clone, PartialEq)]
struct Block {
    c0: usize,
    v: usize,
    /// `[depth][v]`: tap `t`'s weights of the block's channels.
    weights: Vec<Lanes>,
    /// `[steps][v]`: each step's values of the block's channels.
    steps: Vec<Lanes>,
}

/// Where a [`Kernel`] writes the outputs of one image.
pub enum Store<'a> {
    /// Channel-last: pixel `p`'s channel `c` at `y[pos[p] + c]`, for every `c` below
    /// [`Kernel::stride`] (the channels past `C_out` get zeros: their weights, bias and step
    /// values are 0).
    ChannelLast {
        /// The image's output.
        y: &'a mut [f32],
        /// Offset of every pixel's first channel.
        pos: &'a [usize],
    },
    /// Channel-first: pixel `p`'s channel `c` at `y[c·m + p]` (`m` pixels).
    ChannelFirst {
        /// The image's output, `[C_out, m]`.
        y: &'a mut [f32],
    },
}

/// One block of channels of a [`Kernel`] over one image: what every tile of it reads, and
/// where it stores.
struct Pass<'a, 's> {
    k: &'a Kernel,
    b: &'a Block,
    /// The image's input.
    x: &'a [f32],
    /// The image's pixels.
    m: usize,
    store: &'a mut Store<'s>,
}

/// A convolution's weights, bias and element-wise steps, laid out once for the tiles.
#[derive(Debug, Clone, PartialEq)]
pub struct Kernel {
    c_out: usize,
    /// Input offset of every tap relative to its pixel's first tap, in the weights' order.
    taps: Vec<usize>,
    kinds: Vec<StepKind>,
    blocks: Vec<Block>,
}

/// Vectors per block for `n` vectors of channels: twos, and for an odd count one three (or a
/// lone one). A tile of 2 vectors × 6 pixels keeps 12 accumulators, the two weight vectors
/// and one broadcast value in 15 of the 16 AVX2 registers; 3 vectors × 3 pixels, 13 of them.
fn block_sizes(n: usize) -> Vec<usize> {
    match n {
        0 => Vec::new(),
        1 => vec![1],
        _ if n % 2 == 1 => {
            let mut sizes = vec![2; (n - 3) / 2];
            sizes.push(3);
            sizes
        }
        _ => vec![2; n / 2],
    }
}

impl Kernel {
    /// A kernel for `weights` (`[C_out, depth]` row-major, each row in tap order) whose tap `t`
    /// reads the input at `taps[t]` past its pixel's first tap, followed by the bias
    /// (`[C_out]`, added first) and `steps` (each a kind and its `[C_out]` values) in order.
    ///
    /// # Panics
    /// When `weights`, `bias` or a step's values are not of those lengths.
    pub fn new(
        c_out: usize,
        weights: &[f32],
        taps: Vec<usize>,
        bias: &[f32],
        steps: &[(StepKind, Vec<f32>)],
    ) -> Self {
        let depth = taps.len();
        assert_eq!(
            weights.len(),
            c_out * depth,
            "weights for {c_out} × {depth} taps"
        );
        assert_eq!(bias.len(), c_out, "bias for {c_out} channels");
        for (kind, v) in steps {
            assert_eq!(v.len(), c_out, "{kind:?} values for {c_out} channels");
        }
        let mut kinds = vec![StepKind::Add];
        kinds.extend(steps.iter().map(|(k, _)| *k));
        let values: Vec<&[f32]> = std::iter::once(bias)
            .chain(steps.iter().map(|(_, v)| &v[..]))
            .collect();
        let lanes = |c0: usize, v: usize, value: &dyn Fn(usize) -> f32| -> Vec<Lanes> {
            (0..v)
                .map(|j| {
                    Lanes(std::array::from_fn(|l| {
                        let c = c0 + j * LANES + l;
                        if c < c_out { value(c) } else { 0.0 }
                    }))
                })
                .collect()
        };
        let mut blocks = Vec::new();
        let mut c0 = 0;
        for v in block_sizes(c_out.div_ceil(LANES)) {
            let weights = (0..depth)
                .flat_map(|t| lanes(c0, v, &|c| weights[c * depth + t]))
                .collect();
            let steps = values
                .iter()
                .flat_map(|vals| lanes(c0, v, &|c| vals[c]))
                .collect();
            blocks.push(Block {
                c0,
                v,
                weights,
                steps,
            });
            c0 += v * LANES;
        }
        Kernel {
            c_out,
            taps,
            kinds,
            blocks,
        }
    }

    /// Channel stride of a channel-last output: `C_out` rounded up to whole vectors.
    pub fn stride(&self) -> usize {
        self.c_out.div_ceil(LANES) * LANES
    }

    /// Largest input offset of a tap past its pixel's first tap.
    pub fn reach(&self) -> usize {
        self.taps.iter().copied().max().unwrap_or(0)
    }

    /// Compute `m` output pixels of one image: pixel `p`'s first tap is `x[bases[p]]`, `bases`
    /// holding `m +` [`MAX_TILE`] offsets (the ones past `m` repeat a valid one), each at most
    /// `x.len() − 1 −` [`Self::reach`].
    ///
    /// # Panics
    /// When `bases` or `store` break those bounds.
    pub fn run(&self, x: &[f32], bases: &[usize], m: usize, mut store: Store<'_>) {
        let tiles = m + MAX_TILE;
        assert!(
            bases.len() >= tiles,
            "{} pixel offsets for {m} pixels",
            bases.len()
        );
        let far = bases[..tiles].iter().max().copied().unwrap_or(0) + self.reach();
        assert!(far < x.len(), "a tap at {far} of {} input values", x.len());
        match &store {
            Store::ChannelLast { y, pos } => {
                assert!(
                    pos.len() >= m,
                    "{} output offsets for {m} pixels",
                    pos.len()
                );
                let top = pos[..m].iter().max().copied().unwrap_or(0) + self.stride();
                assert!(top <= y.len(), "outputs to {top} of {}", y.len());
            }
            Store::ChannelFirst { y } => assert!(self.c_out * m <= y.len()),
        }
        // Chunk by chunk of pixels, every block of channels while the chunk's input is in the
        // first- or second-level cache.
        for p0 in (0..m).step_by(CHUNK) {
            let pixels = p0..m.min(p0 + CHUNK);
            for b in &self.blocks {
                let mut pass = Pass {
                    k: self,
                    b,
                    x,
                    m,
                    store: &mut store,
                };
                let pixels = pixels.clone();
                match b.v {
                    1 => run_block::<1, 8>(&mut pass, bases, pixels),
                    3 => run_block::<3, 3>(&mut pass, bases, pixels),
                    _ => run_block::<2, 6>(&mut pass, bases, pixels),
                }
            }
        }
    }
}

/// `pass`'s block (of `V` vectors) over `pixels`, on this machine's vector unit.
fn run_block<const V: usize, const N: usize>(
    pass: &mut Pass<'_, '_>,
    bases: &[usize],
    pixels: std::ops::Range<usize>,
) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU has AVX2 and FMA; `Kernel::run` checked the bounds `tiles` relies on.
        #[allow(unsafe_code)]
        unsafe {
            avx2::tiles::<V, N>(pass, bases, pixels)
        };
        return;
    }
    #[cfg(target_arch = "aarch64")]
    {
        // SAFETY: NEON is part of every aarch64 target; `Kernel::run` checked the bounds.
        #[allow(unsafe_code)]
        unsafe {
            neon::tiles::<V, N>(pass, bases, pixels)
        };
        return;
    }
    #[allow(unreachable_code)]
    for_tiles::<N>(bases, pixels, |base, p0, valid| {
        // SAFETY: plain arrays; `Kernel::run` checked the bounds.
        #[allow(unsafe_code)]
        unsafe {
            tile::<[f32; LANES], V, N>(pass, base, p0, valid)
        }
    });
}

/// The vector operations a tile needs, on one vector of [`LANES`] f32.
///
/// # Safety
/// Every method may be a CPU instruction of a feature the caller must have checked; the
/// pointers must be valid for `LANES` values (one for `splat_at`), `load`'s aligned for a
/// [`Lanes`].
#[allow(unsafe_code)]
unsafe trait Vector: Copy {
    unsafe fn zero() -> Self;
    unsafe fn load(p: *const f32) -> Self;
    unsafe fn splat_at(p: *const f32) -> Self;
    /// `self + a·b`, rounded once.
    unsafe fn fma(self, a: Self, b: Self) -> Self;
    unsafe fn add(self, o: Self) -> Self;
    unsafe fn mul(self, o: Self) -> Self;
    unsafe fn max(self, o: Self) -> Self;
    unsafe fn store(self, p: *mut f32);
}

/// Plain arrays: what any target computes, one lane at a time.
// SAFETY: plain loads and stores within the LANES values the caller vouches for.
#[allow(unsafe_code)]
unsafe impl Vector for [f32; LANES] {
    #[inline(always)]
    unsafe fn zero() -> Self {
        [0.0; LANES]
    }
    #[inline(always)]
    unsafe fn load(p: *const f32) -> Self {
        unsafe { *(p as *const [f32; LANES]) }
    }
    #[inline(always)]
    unsafe fn splat_at(p: *const f32) -> Self {
        unsafe { [*p; LANES] }
    }
    #[inline(always)]
    unsafe fn fma(self, a: Self, b: Self) -> Self {
        std::array::from_fn(|l| a[l].mul_add(b[l], self[l]))
    }
    #[inline(always)]
    unsafe fn add(self, o: Self) -> Self {
        std::array::from_fn(|l| self[l] + o[l])
    }
    #[inline(always)]
    unsafe fn mul(self, o: Self) -> Self {
        std::array::from_fn(|l| self[l] * o[l])
    }
    #[inline(always)]
    unsafe fn max(self, o: Self) -> Self {
        std::array::from_fn(|l| self[l].max(o[l]))
    }
    #[inline(always)]
    unsafe fn store(self, p: *mut f32) {
        unsafe { std::ptr::copy_nonoverlapping(self.as_ptr(), p, LANES) }
    }
}

/// The entry points of one instruction set's tiles, for vectors `$v` built with `$features`:
/// `tiles` (every tile of a block) and `one` (a tile, out of line).
macro_rules! entry_points {
    ($v:ty, $features:literal, $safety:literal) => {
        /// [`super::tile`] over every tile of `pixels`, on this instruction set's registers.
        ///
        /// # Safety
        #[doc = $safety]
        #[target_feature(enable = $features)]
        pub(super) unsafe fn tiles<const V: usize, const N: usize>(
            pass: &mut Pass<'_, '_>,
            bases: &[usize],
            pixels: std::ops::Range<usize>,
        ) {
            super::for_tiles::<N>(bases, pixels, |base, p0, valid| {
                // SAFETY: as for this function.
                unsafe { one::<V, N>(pass, base, p0, valid) }
            });
        }

        /// One tile ([`super::tile`]), kept out of line so that the loop over tiles holds few
        /// values: inlined, its induction variables spill, which costs a shallow convolution
        /// (9 taps) more than the call.
        ///
        /// # Safety
        /// As for [`tiles`].
        #[target_feature(enable = $features)]
        #[inline(never)]
        unsafe fn one<const V: usize, const N: usize>(
            pass: &mut Pass<'_, '_>,
            base: &[usize; N],
            p0: usize,
            valid: usize,
        ) {
            unsafe { super::tile::<$v, V, N>(pass, base, p0, valid) }
        }
    };
}

#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
mod avx2 {
    use super::{LANES, Pass, Vector};
    use std::arch::x86_64::*;

    /// One AVX2 register.
    #[derive(Clone, Copy)]
    struct Ymm(__m256);

    // SAFETY: AVX2 and FMA instructions, which `tiles`'s callers checked for.
    unsafe impl Vector for Ymm {
        #[inline(always)]
        unsafe fn zero() -> Self {
            Ymm(unsafe { _mm256_setzero_ps() })
        }
        #[inline(always)]
        unsafe fn load(p: *const f32) -> Self {
            Ymm(unsafe { _mm256_load_ps(p) })
        }
        #[inline(always)]
        unsafe fn splat_at(p: *const f32) -> Self {
            Ymm(unsafe { _mm256_broadcast_ss(&*p) })
        }
        #[inline(always)]
        unsafe fn fma(self, a: Self, b: Self) -> Self {
            Ymm(unsafe { _mm256_fmadd_ps(a.0, b.0, self.0) })
        }
        #[inline(always)]
        unsafe fn add(self, o: Self) -> Self {
            Ymm(unsafe { _mm256_add_ps(self.0, o.0) })
        }
        #[inline(always)]
        unsafe fn mul(self, o: Self) -> Self {
            Ymm(unsafe { _mm256_mul_ps(self.0, o.0) })
        }
        #[inline(always)]
        unsafe fn max(self, o: Self) -> Self {
            Ymm(unsafe { _mm256_max_ps(self.0, o.0) })
        }
        #[inline(always)]
        unsafe fn store(self, p: *mut f32) {
            unsafe { _mm256_storeu_ps(p, self.0) }
        }
    }

    const _: () = assert!(LANES == 8);

    entry_points!(
        Ymm,
        "avx2,fma",
        "The CPU has AVX2 and FMA, and the bounds of [`super::Kernel::run`] hold."
    );
}

#[cfg(target_arch = "aarch64")]
#[allow(unsafe_code)]
mod neon {
    use super::{LANES, Pass, Vector};
    use std::arch::aarch64::*;

    /// Two NEON registers.
    #[derive(Clone, Copy)]
    struct Q2(float32x4_t, float32x4_t);

    // SAFETY: NEON instructions, part of every aarch64 target.
    unsafe impl Vector for Q2 {
        #[inline(always)]
        unsafe fn zero() -> Self {
            unsafe { Q2(vdupq_n_f32(0.0), vdupq_n_f32(0.0)) }
        }
        #[inline(always)]
        unsafe fn load(p: *const f32) -> Self {
            unsafe { Q2(vld1q_f32(p), vld1q_f32(p.add(4))) }
        }
        #[inline(always)]
        unsafe fn splat_at(p: *const f32) -> Self {
            unsafe {
                let v = vld1q_dup_f32(p);
                Q2(v, v)
            }
        }
        #[inline(always)]
        unsafe fn fma(self, a: Self, b: Self) -> Self {
            unsafe { Q2(vfmaq_f32(self.0, a.0, b.0), vfmaq_f32(self.1, a.1, b.1)) }
        }
        #[inline(always)]
        unsafe fn add(self, o: Self) -> Self {
            unsafe { Q2(vaddq_f32(self.0, o.0), vaddq_f32(self.1, o.1)) }
        }
        #[inline(always)]
        unsafe fn mul(self, o: Self) -> Self {
            unsafe { Q2(vmulq_f32(self.0, o.0), vmulq_f32(self.1, o.1)) }
        }
        #[inline(always)]
        unsafe fn max(self, o: Self) -> Self {
            unsafe { Q2(vmaxnmq_f32(self.0, o.0), vmaxnmq_f32(self.1, o.1)) }
        }
        #[inline(always)]
        unsafe fn store(self, p: *mut f32) {
            unsafe {
                vst1q_f32(p, self.0);
                vst1q_f32(p.add(4), self.1);
            }
        }
    }

    const _: () = assert!(LANES == 8);

    entry_points!(Q2, "neon", "The bounds of [`super::Kernel::run`] hold.");
}

/// Every tile of `N` pixels of `pixels`: `f(offsets of its pixels' first taps, its first
/// pixel, how many of its pixels to store)`.
#[inline(always)]
fn for_tiles<const N: usize>(
    bases: &[usize],
    pixels: std::ops::Range<usize>,
    mut f: impl FnMut(&[usize; N], usize, usize),
) {
    let end = pixels.end;
    for p0 in pixels.step_by(N) {
        let base: &[usize; N] = bases[p0..p0 + N]
            .try_into()
            .unwrap_or_else(|_| unreachable!());
        f(base, p0, N.min(end - p0));
    }
}

/// One tile of `pass`'s block (of `V` vectors): the `N` pixels whose first taps are at `base`,
/// the first of them pixel `p0`, the first `valid` of them stored, on vectors `T`.
///
/// # Safety
/// `T`'s instructions are available, and the bounds of [`Kernel::run`] hold.
#[inline(always)]
#[allow(unsafe_code)]
unsafe fn tile<T: Vector, const V: usize, const N: usize>(
    pass: &mut Pass<'_, '_>,
    base: &[usize; N],
    p0: usize,
    valid: usize,
) {
    let (k, b, x, m) = (pass.k, pass.b, pass.x, pass.m);
    let store = &mut *pass.store;
    debug_assert_eq!(b.weights.len(), k.taps.len() * V);
    let w = b.weights.as_ptr() as *const f32;
    let steps = b.steps.as_ptr() as *const f32;
    let xp = x.as_ptr();
    {
        // SAFETY (every block below): `Kernel::run` checked that each tap of each pixel of
        // `bases` lies in `x` and each store in `y`; a block's weights are `depth × V` vectors
        // and its steps `kinds × V`, each aligned as a `Lanes`.
        unsafe {
            let mut acc = [[T::zero(); V]; N];
            let mut wt = w;
            for &off in &k.taps {
                let mut wv = [T::zero(); V];
                for (v, slot) in wv.iter_mut().enumerate() {
                    *slot = T::load(wt.add(v * LANES));
                }
                for n in 0..N {
                    let xv = T::splat_at(xp.add(base[n] + off));
                    for v in 0..V {
                        acc[n][v] = acc[n][v].fma(wv[v], xv);
                    }
                }
                wt = wt.add(V * LANES);
            }
            for (i, &kind) in k.kinds.iter().enumerate() {
                for v in 0..V {
                    let sv = T::load(steps.add((i * V + v) * LANES));
                    for a in acc.iter_mut() {
                        a[v] = match kind {
                            StepKind::Add => a[v].add(sv),
                            StepKind::Max => a[v].max(sv),
                            StepKind::Mul => a[v].mul(sv),
                        };
                    }
                }
            }
            match store {
                Store::ChannelLast { y, pos } => {
                    let yp = y.as_mut_ptr();
                    for (a, &q) in acc.iter().zip(&pos[p0..p0 + valid]) {
                        for (v, av) in a.iter().enumerate() {
                            av.store(yp.add(q + b.c0 + v * LANES));
                        }
                    }
                }
                Store::ChannelFirst { y } => {
                    for (n, a) in acc.iter().enumerate().take(valid) {
                        for (j, av) in a.iter().enumerate() {
                            let mut lanes = [0f32; LANES];
                            av.store(lanes.as_mut_ptr());
                            for (l, &v) in lanes.iter().enumerate() {
                                let c = b.c0 + j * LANES + l;
                                if c < k.c_out {
                                    y[c * m + p0 + n] = v;
                                }
                            }
                        }
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blocks_cover_every_vector_in_twos_and_at_most_one_other() {
        for n in 1..=20 {
            let sizes = block_sizes(n);
            assert_eq!(sizes.iter().sum::<usize>(), n, "{n}: {sizes:?}");
            let others = sizes.iter().filter(|&&v| v != 2).count();
            assert_eq!(others, n % 2, "{n}: {sizes:?}");
            assert!(n == 1 || !sizes.contains(&1), "{n}: {sizes:?}");
        }
        assert_eq!(block_sizes(5), [2, 3]);
        assert_eq!(block_sizes(3), [3]);
    }

    /// A 1-D "convolution" of 3 taps over a row, against the sum written out, for channel
    /// counts that fill a block of two vectors, need a block of one, or fill no vector, and
    /// pixel counts below, at and past one tile.
    #[test]
    fn every_output_is_the_chain_of_its_taps_then_the_steps() {
        for (c_out, m) in [(11, 7), (36, 25), (3, 13), (16, 12)] {
            let taps = vec![0, 1, 2];
            let weights: Vec<f32> = (0..c_out * 3).map(|i| (i as f32 * 0.37).sin()).collect();
            let bias: Vec<f32> = (0..c_out).map(|c| c as f32 * 0.1 - 0.5).collect();
            let scale: Vec<f32> = (0..c_out).map(|c| 1.0 - c as f32 * 0.05).collect();
            let shift: Vec<f32> = (0..c_out).map(|c| (c as f32).cos()).collect();
            let steps = vec![
                (StepKind::Max, vec![0.0; c_out]),
                (StepKind::Mul, scale.clone()),
                (StepKind::Add, shift.clone()),
            ];
            let k = Kernel::new(c_out, &weights, taps, &bias, &steps);
            let cs = c_out.div_ceil(LANES) * LANES;
            assert_eq!(k.stride(), cs);
            assert_eq!(k.reach(), 2);
            let x: Vec<f32> = (0..m + 2).map(|i| (i as f32 * 0.71).cos()).collect();
            let mut bases: Vec<usize> = (0..m).collect();
            bases.resize(m + MAX_TILE, m - 1);
            let want = |c: usize, p: usize| {
                let mut s = 0f32;
                for t in 0..3 {
                    s = weights[c * 3 + t].mul_add(x[p + t], s);
                }
                (s + bias[c]).max(0.0) * scale[c] + shift[c]
            };
            let mut first = vec![f32::NAN; c_out * m];
            k.run(&x, &bases, m, Store::ChannelFirst { y: &mut first });
            // Pixels one slot apart, so that a store past a pixel's channels would show.
            let pos: Vec<usize> = (0..m).map(|p| 2 * p * cs).collect();
            let mut last = vec![f32::NAN; 2 * m * cs];
            k.run(
                &x,
                &bases,
                m,
                Store::ChannelLast {
                    y: &mut last,
                    pos: &pos,
                },
            );
            for c in 0..c_out {
                for p in 0..m {
                    let w = want(c, p).to_bits();
                    assert_eq!(first[c * m + p].to_bits(), w, "{c_out}: {c} {p}");
                    assert_eq!(last[2 * p * cs + c].to_bits(), w, "{c_out}: {c} {p}");
                }
            }
            for p in 0..m {
                let past = &last[2 * p * cs..][c_out..2 * cs];
                // The channels past C_out hold zeros, and the slot after a pixel is untouched.
                assert!(past[..cs - c_out].iter().all(|&v| v == 0.0), "{c_out}: {p}");
                assert!(
                    past[cs - c_out..].iter().all(|v| v.is_nan()),
                    "{c_out}: {p}"
                );
            }
        }
    }
}
