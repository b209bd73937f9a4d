//! Speckle filter (OpenCV's `filterSpeckles`): small connected blobs of similar disparity that
//! differ from their surroundings are mismatches far more often than real objects, so blobs of
//! fewer than `max_size` pixels are invalidated. Neighbours (4-connected) belong to one blob when
//! their disparities differ by at most `max_diff`.

/// Sets every blob smaller than `max_size` pixels to NaN, in place.
pub fn filter(disparity: &mut [f32], width: usize, height: usize, max_size: usize, max_diff: f32) {
    if max_size == 0 || width == 0 {
        return;
    }
    let mut small = Vec::new();
    let d = &*disparity;
    crate::components::for_each(
        width,
        height,
        |i| d[i].is_finite(),
        |i, n| (d[n] - d[i]).abs() <= max_diff,
        |blob| {
            if blob.len() < max_size {
                small.extend_from_slice(blob);
            }
        },
    );
    for i in small {
        disparity[i] = f32::NAN;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_islands_go_large_regions_stay() {
        let (w, h) = (10, 10);
        let mut d = vec![5.0f32; w * h];
        // A 2x2 island at 20 px inside the 5 px plane.
        for (u, v) in [(3, 3), (4, 3), (3, 4), (4, 4)] {
            d[v * w + u] = 20.0;
        }
        filter(&mut d, w, h, 5, 1.0);
        assert!(d[3 * w + 3].is_nan() && d[4 * w + 4].is_nan());
        assert_eq!(d[0], 5.0);
        assert_eq!(d.iter().filter(|x| x.is_nan()).count(), 4);
    }
}
