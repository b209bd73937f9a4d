//! 4-connected components of a row-major grid, found by flood fill: the speckle filter's blobs of
//! similar disparity ([`crate::matcher::speckle`]) and the segment fill's flat regions of one colour
//! ([`crate::plane_fill`]).

/// Calls `visit` with the pixels (row-major indices) of each component of a `width` x `height`
/// grid, in the order of their first pixel. Only pixels for which `member` holds belong to one;
/// a member's 4-neighbour `n` joins the component of member `i` when `joins(i, n)`.
pub fn for_each(
    width: usize,
    height: usize,
    member: impl Fn(usize) -> bool,
    joins: impl Fn(usize, usize) -> bool,
    mut visit: impl FnMut(&[usize]),
) {
    let mut seen = vec![false; width * height];
    let mut stack = Vec::new();
    let mut members = Vec::new();
    for seed in 0..width * height {
        if seen[seed] || !member(seed) {
            continue;
        }
        seen[seed] = true;
        stack.push(seed);
        members.clear();
        while let Some(i) = stack.pop() {
            members.push(i);
            let (u, v) = (i % width, i / width);
            let neighbours = [
                (u > 0).then(|| i - 1),
                (u + 1 < width).then(|| i + 1),
                (v > 0).then(|| i - width),
                (v + 1 < height).then(|| i + width),
            ];
            for n in neighbours.into_iter().flatten() {
                if !seen[n] && member(n) && joins(i, n) {
                    seen[n] = true;
                    stack.push(n);
                }
            }
        }
        visit(&members);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn components_are_4_connected_members_that_join() {
        // 0 = not a member; 1 and 2 = two kinds that join only their own kind.
        #[rustfmt::skip]
        let grid = [
            1, 1, 0, 2,
            0, 1, 0, 2,
            2, 0, 1, 1,
        ];
        let mut found = Vec::new();
        for_each(4, 3, |i| grid[i] != 0, |i, n| grid[i] == grid[n], |m| found.push(m.to_vec()));
        for c in &mut found {
            c.sort();
        }
        // The diagonal between 5 and 10 does not connect them.
        assert_eq!(found, vec![vec![0, 1, 5], vec![3, 7], vec![8], vec![10, 11]]);
        for_each(0, 0, |_| true, |_, _| true, |_| panic!("an empty grid has no component"));
    }
}
