//! The survey's samples in square cells, for the samples near a point.

use crate::physics::{Pose, Vec3};

use super::*;

/// The survey's sample centres in square cells, for the samples near a point.
pub(super) struct Grid {
    pub(super) cell: f64,
    /// Each cell's samples: a range of `order`.
    pub(super) cells: std::collections::HashMap<(i64, i64), std::ops::Range<usize>>,
    /// The samples' indices by cell.
    pub(super) order: Vec<usize>,
    pub(super) centres: Vec<Vec3>,
}

impl Grid {
    /// Cells of a size that holds about 32 samples each, over the samples' horizontal extent.
    pub(super) fn new(poses: &[Pose]) -> Self {
        let centres: Vec<Vec3> = poses.iter().map(|p| p.centre).collect();
        let (mut lo, mut hi) = (Vec3::repeat(f64::INFINITY), Vec3::repeat(f64::NEG_INFINITY));
        for c in &centres {
            lo = lo.inf(c);
            hi = hi.sup(c);
        }
        let area = ((hi.x - lo.x).max(1.0) * (hi.y - lo.y).max(1.0)).max(1.0);
        let cell = (32.0 * area / centres.len().max(1) as f64).sqrt();
        let cell = if cell.is_finite() && cell > 0.0 {
            cell
        } else {
            1.0
        };
        // The samples by cell (in their order within one), each cell a range of them: a
        // counting sort, one look-up a run of samples in the same cell (a line's consecutive
        // samples mostly are).
        let mut id_of: std::collections::HashMap<(i64, i64), usize> =
            std::collections::HashMap::new();
        let mut counts: Vec<usize> = Vec::new();
        let mut last: Option<((i64, i64), usize)> = None;
        let cell_of: Vec<usize> = centres
            .iter()
            .map(|c| {
                let key = Self::key(cell, c);
                let id = match last {
                    Some((k, id)) if k == key => id,
                    _ => {
                        let next = counts.len();
                        let id = *id_of.entry(key).or_insert(next);
                        if id == next {
                            counts.push(0);
                        }
                        last = Some((key, id));
                        id
                    }
                };
                counts[id] += 1;
                id
            })
            .collect();
        let mut starts = Vec::with_capacity(counts.len() + 1);
        let mut total = 0;
        starts.push(0);
        for c in &counts {
            total += c;
            starts.push(total);
        }
        let mut fill = starts.clone();
        let mut order = vec![0; cell_of.len()];
        for (i, &id) in cell_of.iter().enumerate() {
            order[fill[id]] = i;
            fill[id] += 1;
        }
        let cells = id_of
            .into_iter()
            .map(|(key, id)| (key, starts[id]..starts[id + 1]))
            .collect();
        Self {
            cell,
            cells,
            order,
            centres,
        }
    }

    pub(super) fn key(cell: f64, c: &Vec3) -> (i64, i64) {
        ((c.x / cell).floor() as i64, (c.y / cell).floor() as i64)
    }

    /// The samples within `reach` (m) of `at` horizontally, with their distances.
    pub(super) fn near(&self, at: &Vec3, reach: f64) -> Vec<(f64, usize)> {
        let mut out = Vec::new();
        if !(reach.is_finite() && reach >= 0.0) {
            return out;
        }
        let (x0, y0) = Self::key(self.cell, &(at - Vec3::new(reach, reach, 0.0)));
        let (x1, y1) = Self::key(self.cell, &(at + Vec3::new(reach, reach, 0.0)));
        // A reach of more cells than the grid holds: every cell, once.
        let span = |a: i64, b: i64| b.saturating_sub(a).saturating_add(1);
        if span(x0, x1).saturating_mul(span(y0, y1)) as f64 > self.cells.len() as f64 {
            for members in self.order.chunks(1 << 12) {
                self.push_near(members, at, reach, &mut out);
            }
            return out;
        }
        for x in x0..=x1 {
            for y in y0..=y1 {
                if let Some(members) = self.cells.get(&(x, y)) {
                    self.push_near(&self.order[members.clone()], at, reach, &mut out);
                }
            }
        }
        out
    }

    pub(super) fn push_near(
        &self,
        members: &[usize],
        at: &Vec3,
        reach: f64,
        out: &mut Vec<(f64, usize)>,
    ) {
        for &i in members {
            let d = horizontal(&self.centres[i], at);
            if d <= reach {
                out.push((d, i));
            }
        }
    }
}
