//! Speckle filter (OpenCV's `filterSpeckles`): small connected blobs of similar disparity that
//! differ from their surroundings are mismatches far more often than real objects, so blobs of
//! fewer than `max_size` pixels are invalidated. Neighbours (4-connected) belong to one blob when
//! their disparities differ by at most `max_diff`.

/// Sets every blob smaller than `max_size` pixels to NaN, in place.
pub fn filter(disparity: &mut [f32], width: usize, height: usize, max_size: usize, max_diff: f32) {
    if max_size == 0 || width == 0 {
        return;
    }
    let mut label = vec![0u32; width * height];
    let mut stack = Vec::new();
    let mut members = Vec::new();
    let mut next = 0u32;
    for seed in 0..width * height {
        if label[seed] != 0 || !disparity[seed].is_finite() {
            continue;
        }
        next += 1;
        label[seed] = next;
        stack.push(seed);
        members.clear();
        while let Some(i) = stack.pop() {
            members.push(i);
            let (u, v) = (i % width, i / width);
            let d = disparity[i];
            let neighbours = [
                (u > 0).then(|| i - 1),
                (u + 1 < width).then(|| i + 1),
                (v > 0).then(|| i - width),
                (v + 1 < height).then(|| i + width),
            ];
            for n in neighbours.into_iter().flatten() {
                if label[n] == 0 && disparity[n].is_finite() && (disparity[n] - d).abs() <= max_diff {
                    label[n] = next;
                    stack.push(n);
                }
            }
        }
        if members.len() < max_size {
            for &i in &members {
                disparity[i] = f32::NAN;
            }
        }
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
