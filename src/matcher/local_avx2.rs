//! Local matching's per-pixel pass (`local::match_row`) with the band in two AVX2 registers of 16
//! `u16` candidates each. Sliding the band one column is two additions and two subtractions, and
//! the winner's search (least cost, its first position, least cost outside its neighbours) a
//! dozen vector instructions, where the scalar loops over a band of two dozen costs ran mostly
//! scalar (min and position passes of cmov chains). Same results as the scalar pass, bit for bit.

/// Candidates the registers hold: bands of 2r + 1 <= 32 (radius up to 15) take this pass.
pub(super) const LANES: usize = 32;

#[cfg(target_arch = "x86_64")]
pub(super) use x86::match_row;

#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    use super::LANES;
    use crate::matcher::local::{match_row_with, sub_pixel, BandSums, LocalMatchConfig, Row};

    /// A band of `LANES` candidates; lanes past the band's length hold whatever followed it in
    /// the column sums, and `Band::padded` masks them.
    #[derive(Clone, Copy)]
    struct Band {
        lo: __m256i,
        hi: __m256i,
    }

    impl Band {
        #[target_feature(enable = "avx2")]
        fn zero() -> Self {
            Self { lo: _mm256_setzero_si256(), hi: _mm256_setzero_si256() }
        }

        /// The `LANES` sums from `at` (`Row::sums` carries that much padding).
        #[target_feature(enable = "avx2")]
        fn load(sums: &[u16], at: usize) -> Self {
            let s = &sums[at..at + LANES];
            // SAFETY: `s` holds 32 u16, two unaligned 256-bit loads' worth.
            unsafe {
                let p = s.as_ptr().cast::<__m256i>();
                Self { lo: _mm256_loadu_si256(p), hi: _mm256_loadu_si256(p.add(1)) }
            }
        }

        /// Wrapping lane-wise sums and differences: the band's own lanes never wrap (window sums
        /// fit `u16`, see `local::MAX_WINDOW`).
        #[target_feature(enable = "avx2")]
        fn add(self, o: Self) -> Self {
            Self { lo: _mm256_add_epi16(self.lo, o.lo), hi: _mm256_add_epi16(self.hi, o.hi) }
        }

        #[target_feature(enable = "avx2")]
        fn sub(self, o: Self) -> Self {
            Self { lo: _mm256_sub_epi16(self.lo, o.lo), hi: _mm256_sub_epi16(self.hi, o.hi) }
        }

        /// `u16::MAX` in the lanes `mask` sets.
        #[target_feature(enable = "avx2")]
        fn padded(self, mask: Self) -> Self {
            Self { lo: _mm256_or_si256(self.lo, mask.lo), hi: _mm256_or_si256(self.hi, mask.hi) }
        }

        /// Lanes whose index i satisfies lo < i < hi (all ones), the others zero.
        #[target_feature(enable = "avx2")]
        fn lanes_between(lo: i16, hi: i16) -> Self {
            let index_lo = _mm256_setr_epi16(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
            let index_hi = _mm256_add_epi16(index_lo, _mm256_set1_epi16(16));
            let (lo, hi) = (_mm256_set1_epi16(lo), _mm256_set1_epi16(hi));
            let between = |i| _mm256_and_si256(_mm256_cmpgt_epi16(i, lo), _mm256_cmpgt_epi16(hi, i));
            Self { lo: between(index_lo), hi: between(index_hi) }
        }

        /// The least lane (unsigned).
        #[target_feature(enable = "avx2,sse4.1")]
        fn min(self) -> u16 {
            let m = _mm256_min_epu16(self.lo, self.hi);
            let m = _mm_min_epu16(_mm256_castsi256_si128(m), _mm256_extracti128_si256::<1>(m));
            _mm_extract_epi16::<0>(_mm_minpos_epu16(m)) as u16
        }

        /// The first lane equal to `v` (`LANES` when none is).
        #[target_feature(enable = "avx2")]
        fn first_equal(self, v: u16) -> usize {
            let v = _mm256_set1_epi16(v as i16);
            let lo = _mm256_movemask_epi8(_mm256_cmpeq_epi16(self.lo, v)) as u32;
            let hi = _mm256_movemask_epi8(_mm256_cmpeq_epi16(self.hi, v)) as u32;
            // Two mask bits per 16-bit lane.
            ((u64::from(lo) | u64::from(hi) << 32).trailing_zeros() / 2) as usize
        }

        #[target_feature(enable = "avx2")]
        fn to_array(self) -> [u16; LANES] {
            let mut out = [0u16; LANES];
            // SAFETY: `out` holds 32 u16, two unaligned 256-bit stores' worth.
            unsafe {
                let p = out.as_mut_ptr().cast::<__m256i>();
                _mm256_storeu_si256(p, self.lo);
                _mm256_storeu_si256(p.add(1), self.hi);
            }
            out
        }
    }

    /// `local::winner` of the band's first n lanes (`beyond` sets the others): the same
    /// uniqueness test as `selection::unique_minimum` (the rival is the least cost outside the
    /// winner and its neighbours; none when only padding is left) and the same parabola.
    #[target_feature(enable = "avx2,sse4.1")]
    fn winner(band: Band, beyond: Band, n: usize, cfg: &LocalMatchConfig) -> Option<f32> {
        let band = band.padded(beyond);
        let best = band.min();
        let i = band.first_equal(best);
        let rival = band.padded(Band::lanes_between(i as i16 - 2, i as i16 + 2)).min();
        // Window sums stay below u16::MAX, so MAX is padding only.
        if rival != u16::MAX && (rival as f32) * (1.0 - cfg.uniqueness) < best as f32 {
            return None;
        }
        if i == 0 || i + 1 == n {
            return None;
        }
        let costs = band.to_array();
        sub_pixel(i, [costs[i - 1], best, costs[i + 1]], cfg)
    }

    /// A band of n <= `LANES` candidates in registers, for `local::match_row_with`.
    struct Registers {
        band: Band,
        /// All ones in the lanes past n.
        beyond: Band,
        n: usize,
    }

    impl Registers {
        #[target_feature(enable = "avx2")]
        fn new(n: usize) -> Self {
            assert!(n <= LANES, "a band of {n} does not fit the registers");
            Self { band: Band::zero(), beyond: Band::lanes_between(n as i16 - 1, LANES as i16), n }
        }
    }

    // SAFETY (each `unsafe` block below): a `Registers` is only made by `Registers::new`, which
    // needs AVX2, and only inside `match_row`, which the caller runs on a CPU with AVX2 and SSE4.1.
    impl BandSums for Registers {
        #[inline(always)]
        fn rebuild(&mut self, sums: &[u16], bases: impl Iterator<Item = usize>) {
            unsafe {
                self.band = Band::zero();
                for base in bases {
                    self.band = self.band.add(Band::load(sums, base));
                }
            }
        }

        #[inline(always)]
        fn slide(&mut self, sums: &[u16], entering: usize, leaving: usize) {
            unsafe { self.band = self.band.add(Band::load(sums, entering)).sub(Band::load(sums, leaving)) }
        }

        #[inline(always)]
        fn winner(&self, cfg: &LocalMatchConfig) -> Option<f32> {
            unsafe { winner(self.band, self.beyond, self.n, cfg) }
        }
    }

    /// `local::match_row` for bands of at most `LANES` candidates.
    #[target_feature(enable = "avx2,sse4.1")]
    pub(in crate::matcher) fn match_row(row: &Row, out_row: &mut [f32], cfg: &LocalMatchConfig) -> usize {
        match_row_with(row, out_row, cfg, &mut Registers::new(row.n))
    }
}
