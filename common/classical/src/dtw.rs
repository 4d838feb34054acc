//! k-nearest neighbours under multivariate dynamic time warping, the paper's DTW-KNN baseline
//! (sktime's `KNeighborsTimeSeriesClassifier` with `distance="dtw"`, k = 3), made fast without
//! changing its answer.
//!
//! The distance is dependent DTW: one warping path for all channels, the cost of aligning step
//! `i` of one window with step `j` of the other being the squared Euclidean distance between
//! their channel vectors, summed along the path (no square root, as sktime). A Sakoe-Chiba band
//! limits `|i - j|` to a radius; [`Band::Full`] is the paper's unconstrained setting.
//!
//! The pruned search returns exactly the brute-force neighbours, ordered by (distance, training
//! index). Candidates are visited in order of LB_Kim (first and last steps aligned, which every
//! path does), so the search stops at the first candidate whose LB_Kim exceeds the k-th best
//! distance so far. Each remaining candidate must also pass LB_Keogh both ways (the query
//! against the candidate's envelope, then the candidate against the query's), each abandoned as
//! soon as its partial sum exceeds the k-th best, and then DTW itself is abandoned as soon as a
//! whole row of the cost matrix exceeds it. Only strict excess prunes, so ties resolve as in the
//! brute force. The bounds hold in floating point too: rounding is monotone, the bounds add a
//! subset of smaller non-negative terms than the path does, with the channels summed in the same
//! order.
//!
//! Written by hand: no Rust crate offers multivariate DTW with these bounds.

use std::sync::atomic::{AtomicU32, Ordering};

use rayon::prelude::*;

/// The warping window.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Band {
    /// Any alignment (the paper's setting).
    Full,
    /// Sakoe-Chiba band: step `i` aligns only with steps `j`, `|i - j| <= radius`.
    SakoeChiba { radius: usize },
}

impl Band {
    fn radius(self, length: usize) -> usize {
        match self {
            Band::Full => length.saturating_sub(1),
            Band::SakoeChiba { radius } => radius.min(length.saturating_sub(1)),
        }
    }

    /// `full`, or `band-R`.
    pub fn name(self) -> String {
        match self {
            Band::Full => "full".into(),
            Band::SakoeChiba { radius } => format!("band-{radius}"),
        }
    }
}

/// One neighbour: a training window and its distance to the query.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Neighbour {
    pub index: usize,
    pub distance: f32,
}

impl Neighbour {
    /// The order neighbours are ranked by: distance, then training index.
    fn precedes(&self, other: &Neighbour) -> bool {
        (self.distance, self.index) < (other.distance, other.index)
    }
}

/// How much of the search the bounds saved, for the benchmark.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SearchCounts {
    /// Candidates never looked at past LB_Kim (the search stopped before them).
    pub stopped_by_kim: usize,
    pub pruned_by_keogh_query: usize,
    pub pruned_by_keogh_candidate: usize,
    /// DTW computations started, and those abandoned before their last row.
    pub dtw_started: usize,
    pub dtw_abandoned: usize,
}

impl std::ops::AddAssign for SearchCounts {
    fn add_assign(&mut self, o: Self) {
        self.stopped_by_kim += o.stopped_by_kim;
        self.pruned_by_keogh_query += o.pruned_by_keogh_query;
        self.pruned_by_keogh_candidate += o.pruned_by_keogh_candidate;
        self.dtw_started += o.dtw_started;
        self.dtw_abandoned += o.dtw_abandoned;
    }
}

/// The training windows (z-scored, row-major `count x length x channels`), their labels and
/// the envelopes LB_Keogh needs.
#[derive(Debug, Clone, PartialEq)]
pub struct DtwKnn {
    length: usize,
    channels: usize,
    classes: usize,
    k: usize,
    band: Band,
    windows: Vec<f32>,
    labels: Vec<u16>,
    upper: Vec<f32>,
    lower: Vec<f32>,
}

impl DtwKnn {
    /// Keeps the training windows. Errors name what does not fit.
    pub fn new(
        windows: Vec<f32>,
        labels: Vec<u16>,
        shape: (usize, usize),
        classes: usize,
        k: usize,
        band: Band,
    ) -> Result<Self, String> {
        let (length, channels) = shape;
        let per_window = length * channels;
        if per_window == 0 || windows.len() != labels.len() * per_window {
            return Err(format!(
                "{} values for {} windows of {length} x {channels}",
                windows.len(),
                labels.len()
            ));
        }
        if k == 0 || k > labels.len() {
            return Err(format!("k = {k} with {} training windows", labels.len()));
        }
        if let Some(&l) = labels.iter().find(|&&l| usize::from(l) >= classes) {
            return Err(format!("label {l} with {classes} classes"));
        }
        if let Some(i) = windows.iter().position(|v| !v.is_finite()) {
            return Err(format!(
                "training window {} holds a non-finite value ({})",
                i / per_window,
                windows[i]
            ));
        }
        let radius = band.radius(length);
        let (mut upper, mut lower) = (
            Vec::with_capacity(windows.len()),
            Vec::with_capacity(windows.len()),
        );
        for window in windows.chunks(per_window) {
            let (u, l) = envelope(window, length, channels, radius);
            upper.extend(u);
            lower.extend(l);
        }
        Ok(Self {
            length,
            channels,
            classes,
            k,
            band,
            windows,
            labels,
            upper,
            lower,
        })
    }

    pub fn shape(&self) -> (usize, usize) {
        (self.length, self.channels)
    }

    pub fn classes(&self) -> usize {
        self.classes
    }

    pub fn k(&self) -> usize {
        self.k
    }

    pub fn band(&self) -> Band {
        self.band
    }

    pub fn windows(&self) -> &[f32] {
        &self.windows
    }

    pub fn labels(&self) -> &[u16] {
        &self.labels
    }

    fn window(&self, index: usize) -> &[f32] {
        let n = self.length * self.channels;
        &self.windows[index * n..(index + 1) * n]
    }

    fn slice<'a>(&self, values: &'a [f32], index: usize) -> &'a [f32] {
        let n = self.length * self.channels;
        &values[index * n..(index + 1) * n]
    }

    /// The k nearest training windows by computing every distance in full.
    pub fn neighbours_brute_force(&self, query: &[f32]) -> Vec<Neighbour> {
        crate::simd::wide(Search {
            knn: self,
            query,
            brute_force: true,
        })
        .0
    }

    #[inline(always)]
    fn brute_force(&self, query: &[f32]) -> Vec<Neighbour> {
        let radius = self.band.radius(self.length);
        let mut all: Vec<Neighbour> = (0..self.labels.len())
            .map(|index| Neighbour {
                index,
                distance: dtw(
                    query,
                    self.window(index),
                    self.length,
                    self.channels,
                    radius,
                    f32::INFINITY,
                ),
            })
            .collect();
        all.sort_by(|a, b| a.distance.total_cmp(&b.distance).then(a.index.cmp(&b.index)));
        all.truncate(self.k);
        all
    }

    /// The k nearest training windows, on this thread, and how much the bounds pruned.
    pub fn neighbours(&self, query: &[f32]) -> (Vec<Neighbour>, SearchCounts) {
        crate::simd::wide(Search {
            knn: self,
            query,
            brute_force: false,
        })
    }

    #[inline(always)]
    fn pruned(&self, query: &[f32]) -> (Vec<Neighbour>, SearchCounts) {
        let order = self.kim_order(query);
        let shared = SharedBound::new();
        let query_envelope = envelope(query, self.length, self.channels, self.band.radius(self.length));
        let (best, counts) = self.search(query, &query_envelope, &order, &shared);
        (best, counts)
    }

    /// The k nearest training windows, the training set split over rayon's threads, which share
    /// the best k-th distance found so far.
    pub fn neighbours_parallel(&self, query: &[f32]) -> Vec<Neighbour> {
        let order = self.kim_order(query);
        let shared = SharedBound::new();
        let query_envelope = envelope(query, self.length, self.channels, self.band.radius(self.length));
        let threads = rayon::current_num_threads().max(1);
        // Interleaved, so that every thread starts with candidates of small LB_Kim.
        let parts: Vec<Vec<(f32, usize)>> = (0..threads)
            .map(|t| order.iter().copied().skip(t).step_by(threads).collect())
            .collect();
        let mut merged: Vec<Neighbour> = parts
            .par_iter()
            .flat_map_iter(|part| self.search(query, &query_envelope, part, &shared).0)
            .collect();
        merged.sort_by(|a, b| a.distance.total_cmp(&b.distance).then(a.index.cmp(&b.index)));
        merged.truncate(self.k);
        merged
    }

    /// Candidates with their LB_Kim, smallest first (ties by index).
    #[inline(always)]
    fn kim_order(&self, query: &[f32]) -> Vec<(f32, usize)> {
        let (l, c) = (self.length, self.channels);
        let mut order: Vec<(f32, usize)> = (0..self.labels.len())
            .map(|i| {
                let w = self.window(i);
                let first = step_cost(&query[..c], &w[..c]);
                let kim = if l > 1 {
                    first + step_cost(&query[(l - 1) * c..], &w[(l - 1) * c..])
                } else {
                    first
                };
                (kim, i)
            })
            .collect();
        order.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        order
    }

    /// The search over `order` (candidates sorted by LB_Kim). Candidates that pass the bounds
    /// are gathered into batches of [`LANES`] and their DTW computed together.
    #[inline(always)]
    fn search(
        &self,
        query: &[f32],
        query_envelope: &(Vec<f32>, Vec<f32>),
        order: &[(f32, usize)],
        shared: &SharedBound,
    ) -> (Vec<Neighbour>, SearchCounts) {
        let radius = self.band.radius(self.length);
        let mut best: Vec<Neighbour> = Vec::with_capacity(self.k + 1);
        let mut counts = SearchCounts::default();
        let mut batch = Batch::new(self.length, self.channels);
        let kth_best = |best: &[Neighbour]| {
            let local = if best.len() == self.k {
                best[self.k - 1].distance
            } else {
                f32::INFINITY
            };
            local.min(shared.get())
        };
        let mut position = 0;
        // The batch is empty at the top of every round: each round fills, runs and clears it.
        while position < order.len() {
            // Fill the batch with candidates the bounds cannot rule out, against the k-th best
            // distance so far (it only falls, so ruling out with it now is final).
            while position < order.len() && !batch.is_full() {
                let (kim, index) = order[position];
                let bound = kth_best(&best);
                if kim > bound {
                    counts.stopped_by_kim = order.len() - position;
                    position = order.len();
                    break;
                }
                position += 1;
                let candidate = self.window(index);
                if lb_keogh(
                    query,
                    self.slice(&self.upper, index),
                    self.slice(&self.lower, index),
                    self.channels,
                    bound,
                ) > bound
                {
                    counts.pruned_by_keogh_query += 1;
                    continue;
                }
                if lb_keogh(
                    candidate,
                    &query_envelope.0,
                    &query_envelope.1,
                    self.channels,
                    bound,
                ) > bound
                {
                    counts.pruned_by_keogh_candidate += 1;
                    continue;
                }
                batch.push(index, candidate);
            }
            if batch.is_empty() {
                break;
            }
            let bound = kth_best(&best);
            let distances = batch.dtw(query, self.length, self.channels, radius, bound);
            counts.dtw_started += batch.indices.len();
            for (&index, &distance) in batch.indices.iter().zip(&distances) {
                if distance == f32::INFINITY {
                    counts.dtw_abandoned += 1;
                    continue;
                }
                let found = Neighbour { index, distance };
                if best.len() < self.k || found.precedes(&best[self.k - 1]) {
                    let at = best.iter().position(|b| found.precedes(b)).unwrap_or(best.len());
                    best.insert(at, found);
                    best.truncate(self.k);
                    if best.len() == self.k {
                        shared.lower_to(best[self.k - 1].distance);
                    }
                }
            }
            batch.clear();
        }
        (best, counts)
    }

    /// Class votes of the k neighbours as fractions (they sum to 1), and the winning class: the
    /// most votes, a tie going to the class of the nearest neighbour among the tied.
    pub fn vote(&self, neighbours: &[Neighbour]) -> (Vec<f32>, usize) {
        let mut votes = vec![0usize; self.classes];
        for n in neighbours {
            votes[usize::from(self.labels[n.index])] += 1;
        }
        let most = votes.iter().copied().max().unwrap_or(0);
        let winner = neighbours
            .iter()
            .map(|n| usize::from(self.labels[n.index]))
            .find(|&c| votes[c] == most)
            .unwrap_or(0);
        let total = neighbours.len().max(1) as f32;
        (votes.iter().map(|&v| v as f32 / total).collect(), winner)
    }
}

/// One query's neighbour search, compiled for the CPU's vectors (see [`crate::simd`]).
struct Search<'a> {
    knn: &'a DtwKnn,
    query: &'a [f32],
    brute_force: bool,
}

impl crate::simd::WithSimd for Search<'_> {
    type Output = (Vec<Neighbour>, SearchCounts);

    #[inline(always)]
    fn with_simd<S: crate::simd::Simd>(self, _: S) -> Self::Output {
        if self.brute_force {
            (self.knn.brute_force(self.query), SearchCounts::default())
        } else {
            self.knn.pruned(self.query)
        }
    }
}

/// The k-th best distance any thread has found, as f32 bits: for non-negative floats the bit
/// patterns order as the values do, so an integer `fetch_min` lowers it.
struct SharedBound(AtomicU32);

impl SharedBound {
    fn new() -> Self {
        Self(AtomicU32::new(f32::INFINITY.to_bits()))
    }

    fn get(&self) -> f32 {
        f32::from_bits(self.0.load(Ordering::Relaxed))
    }

    fn lower_to(&self, distance: f32) {
        self.0.fetch_min(distance.to_bits(), Ordering::Relaxed);
    }
}

/// Squared Euclidean distance between two steps' channel vectors.
#[inline(always)]
fn step_cost(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

/// Upper and lower envelope of a window within `radius` steps, per channel.
#[inline(always)]
fn envelope(window: &[f32], length: usize, channels: usize, radius: usize) -> (Vec<f32>, Vec<f32>) {
    let mut upper = vec![f32::NEG_INFINITY; window.len()];
    let mut lower = vec![f32::INFINITY; window.len()];
    for i in 0..length {
        let (from, to) = (i.saturating_sub(radius), (i + radius).min(length - 1));
        for j in from..=to {
            for c in 0..channels {
                let v = window[j * channels + c];
                upper[i * channels + c] = upper[i * channels + c].max(v);
                lower[i * channels + c] = lower[i * channels + c].min(v);
            }
        }
    }
    (upper, lower)
}

/// LB_Keogh of `series` against an envelope: per step, the squared distance of each channel to
/// the envelope, summed per step like [`step_cost`] and then over the steps (the grouping the
/// floating-point argument needs). Stops once the sum exceeds `abandon_above`.
#[inline(always)]
fn lb_keogh(series: &[f32], upper: &[f32], lower: &[f32], channels: usize, abandon_above: f32) -> f32 {
    let mut sum = 0f32;
    for ((s, u), l) in series
        .chunks_exact(channels)
        .zip(upper.chunks_exact(channels))
        .zip(lower.chunks_exact(channels))
    {
        let step: f32 = s
            .iter()
            .zip(u.iter().zip(l))
            .map(|(&v, (&u, &l))| {
                let d = if v > u {
                    v - u
                } else if v < l {
                    l - v
                } else {
                    0.0
                };
                d * d
            })
            .sum();
        sum += step;
        if sum > abandon_above {
            return sum;
        }
    }
    sum
}

/// Candidates whose DTW to the query is computed together, one per vector lane. The recurrence
/// is one serial chain per pair of windows (each cell waits for the one to its left), which
/// leaves the vector units idle on a single pair; sixteen independent pairs fill them (one
/// AVX-512 register, two AVX2 ones).
const LANES: usize = 16;

/// One value per lane.
type Lanes = [f32; LANES];

/// Up to [`LANES`] candidate windows, interleaved: `values[t * channels + c][lane]` is value
/// (step t, channel c) of the window in `lane`; and the two cost-matrix rows their DTW rolls
/// through, allocated once per search rather than once per batch.
struct Batch {
    values: Vec<Lanes>,
    indices: Vec<usize>,
    rows: [Vec<Lanes>; 2],
}

impl Batch {
    fn new(length: usize, channels: usize) -> Self {
        Self {
            values: vec![[0.0; LANES]; length * channels],
            indices: Vec::with_capacity(LANES),
            rows: [vec![[0.0; LANES]; length + 1], vec![[0.0; LANES]; length + 1]],
        }
    }

    fn push(&mut self, index: usize, window: &[f32]) {
        let lane = self.indices.len();
        for (v, &x) in self.values.iter_mut().zip(window) {
            v[lane] = x;
        }
        self.indices.push(index);
    }

    fn is_full(&self) -> bool {
        self.indices.len() == LANES
    }

    fn is_empty(&self) -> bool {
        self.indices.is_empty()
    }

    /// Empties the batch; the lanes' old values stay and are ignored, as unused lanes are.
    fn clear(&mut self) {
        self.indices.clear();
    }
}

impl Batch {
    /// [`dtw`] of `a` against every window of the batch at once: lane `l` of the result is
    /// `dtw(a, window_l, ...)`, the same bits (each lane does the same operations in the same
    /// order), `f32::INFINITY` for a lane once a whole row of it exceeds `abandon_above`. Stops
    /// when every lane in use has.
    #[inline(always)]
    fn dtw(&mut self, a: &[f32], length: usize, channels: usize, radius: usize, abandon_above: f32) -> Lanes {
        let b = &self.values;
        let infinite = [f32::INFINITY; LANES];
        let [previous, current] = &mut self.rows;
        previous.fill(infinite);
        current.fill(infinite);
        previous[0] = [0.0; LANES];
        let mut abandoned: [bool; LANES] = std::array::from_fn(|lane| lane >= self.indices.len());
        for i in 0..length {
            let (from, to) = (i.saturating_sub(radius), (i + radius).min(length - 1));
            let ai = &a[i * channels..(i + 1) * channels];
            current[from] = infinite;
            let mut row_min = infinite;
            for j in from..=to {
                let mut cell = [0f32; LANES];
                for (&x, bc) in ai.iter().zip(&b[j * channels..(j + 1) * channels]) {
                    for (cell, &y) in cell.iter_mut().zip(bc) {
                        *cell += (x - y) * (x - y);
                    }
                }
                let (up_left, up, left) = (previous[j], previous[j + 1], current[j]);
                for l in 0..LANES {
                    cell[l] += up_left[l].min(up[l]).min(left[l]);
                    row_min[l] = row_min[l].min(cell[l]);
                }
                current[j + 1] = cell;
            }
            if to + 2 <= length {
                current[to + 2] = infinite;
            }
            for (abandoned, &m) in abandoned.iter_mut().zip(&row_min) {
                *abandoned |= m > abandon_above;
            }
            if abandoned.iter().all(|&a| a) {
                return infinite;
            }
            std::mem::swap(previous, current);
        }
        let mut distances = previous[length];
        for (d, &abandoned) in distances.iter_mut().zip(&abandoned) {
            if abandoned {
                *d = f32::INFINITY;
            }
        }
        distances
    }
}

/// DTW between two windows within `radius`; `f32::INFINITY` once every cell of a row exceeds
/// `abandon_above` (the final distance could only be larger).
#[inline(always)]
fn dtw(a: &[f32], b: &[f32], length: usize, channels: usize, radius: usize, abandon_above: f32) -> f32 {
    // Rolling rows: `row[j + 1]` is the cumulative cost of aligning the current step of `a`
    // with step `j` of `b`; index 0 is the virtual column before the first step.
    let mut previous = vec![f32::INFINITY; length + 1];
    let mut current = vec![f32::INFINITY; length + 1];
    previous[0] = 0.0;
    for i in 0..length {
        let (from, to) = (i.saturating_sub(radius), (i + radius).min(length - 1));
        let ai = &a[i * channels..(i + 1) * channels];
        current[from] = f32::INFINITY;
        let mut row_min = f32::INFINITY;
        for j in from..=to {
            let best_before = previous[j].min(previous[j + 1]).min(current[j]);
            let cell = step_cost(ai, &b[j * channels..(j + 1) * channels]) + best_before;
            current[j + 1] = cell;
            row_min = row_min.min(cell);
        }
        // The next row reads one cell past this row's band: it must be out of reach.
        if to + 2 <= length {
            current[to + 2] = f32::INFINITY;
        }
        if row_min > abandon_above {
            return f32::INFINITY;
        }
        std::mem::swap(&mut previous, &mut current);
    }
    previous[length]
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn dtw_of_hand_checked_series() {
        // One channel: a = [0, 1, 2], b = [0, 2, 2]. Best path (0,0) (1,1) (2,1) (2,2)... the
        // cheapest is (0,0)=0, (1,0)=1 or (1,1)=1, (2,1)=0, (2,2)=0: total 1.
        assert_eq!(
            dtw(&[0.0, 1.0, 2.0], &[0.0, 2.0, 2.0], 3, 1, 2, f32::INFINITY),
            1.0
        );
        // Without warping (radius 0) it is the squared Euclidean distance: 0 + 1 + 0.
        assert_eq!(
            dtw(&[0.0, 1.0, 2.0], &[0.0, 2.0, 2.0], 3, 1, 0, f32::INFINITY),
            1.0
        );
        // A shifted step: DTW aligns it for free, Euclidean pays 2 x 1.
        let (a, b) = ([0.0, 0.0, 1.0, 1.0], [0.0, 1.0, 1.0, 1.0]);
        assert_eq!(dtw(&a, &b, 4, 1, 3, f32::INFINITY), 0.0);
        assert_eq!(dtw(&a, &b, 4, 1, 0, f32::INFINITY), 1.0);
        // Two channels: the cost of a step is the squared distance of its vector.
        assert_eq!(dtw(&[0.0, 0.0], &[3.0, 4.0], 1, 2, 0, f32::INFINITY), 25.0);
        // Abandoned once a row exceeds the bound.
        assert_eq!(dtw(&[0.0, 0.0], &[3.0, 4.0], 1, 2, 0, 24.0), f32::INFINITY);
    }

    #[test]
    fn batched_lanes_are_the_bits_of_one_pair_at_a_time() {
        let (length, channels) = (30, 3);
        let value = |i: usize| ((i * 7919) % 113) as f32 / 17.0 - 3.0;
        let query: Vec<f32> = (0..length * channels).map(value).collect();
        let windows: Vec<Vec<f32>> = (1..=11)
            .map(|w| (0..length * channels).map(|i| value(i * w + w)).collect())
            .collect();
        let mut batch = Batch::new(length, channels);
        for (index, w) in windows.iter().enumerate() {
            batch.push(index, w);
        }
        for radius in [0, 4, length - 1] {
            let exact: Vec<f32> = windows
                .iter()
                .map(|w| dtw(&query, w, length, channels, radius, f32::INFINITY))
                .collect();
            let lanes = batch.dtw(&query, length, channels, radius, f32::INFINITY);
            assert_eq!(&lanes[..windows.len()], &exact[..], "radius {radius}");
            // Abandoned lanes are infinite, the others unchanged; below zero, all are abandoned
            // at the first row.
            let mut sorted = exact.clone();
            sorted.sort_by(f32::total_cmp);
            let bound = sorted[5];
            let lanes = batch.dtw(&query, length, channels, radius, bound);
            for (l, &d) in lanes[..windows.len()].iter().enumerate() {
                let expected = dtw(&query, &windows[l], length, channels, radius, bound);
                assert_eq!(d, expected, "radius {radius}, lane {l}");
            }
            let none = batch.dtw(&query, length, channels, radius, -1.0);
            assert!(none.iter().all(|d| d.is_infinite()));
        }
    }

    #[test]
    fn votes_take_the_majority_and_break_ties_by_the_nearest() {
        let knn = DtwKnn::new(vec![0.0, 1.0, 2.0], vec![0, 1, 2], (1, 1), 3, 3, Band::Full).unwrap();
        let n = |index, distance| Neighbour { index, distance };
        let (votes, winner) = knn.vote(&[n(2, 0.1), n(1, 0.2), n(0, 0.3)]);
        assert_eq!((votes, winner), (vec![1.0 / 3.0; 3], 2));
        let knn = DtwKnn::new(vec![0.0, 1.0, 2.0], vec![0, 1, 1], (1, 1), 2, 3, Band::Full).unwrap();
        assert_eq!(knn.vote(&[n(0, 0.1), n(1, 0.2), n(2, 0.3)]).1, 1);
    }

    #[test]
    fn bad_training_data_is_refused() {
        assert!(DtwKnn::new(vec![0.0; 5], vec![0, 1], (1, 2), 2, 1, Band::Full).is_err());
        let err = DtwKnn::new(vec![0.0, f32::NAN], vec![0, 1], (1, 1), 2, 1, Band::Full).unwrap_err();
        assert!(err.contains("window 1"), "{err}");
        assert!(DtwKnn::new(vec![0.0; 2], vec![0, 1], (1, 1), 2, 3, Band::Full).is_err());
        assert!(DtwKnn::new(vec![0.0; 2], vec![0, 4], (1, 1), 2, 1, Band::Full).is_err());
    }

    fn windows(count: usize, length: usize, channels: usize) -> impl Strategy<Value = Vec<f32>> {
        // A few whole values make equal distances (ties) common, the hard case for exactness.
        proptest::collection::vec((-2i8..3).prop_map(f32::from), count * length * channels)
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(512))]

        /// The pruned search, sequential and parallel, returns exactly the brute-force
        /// neighbours (same windows, same distances, same order) for any band.
        #[test]
        fn pruned_search_returns_the_brute_force_neighbours(
            (length, channels, count) in (2usize..8, 1usize..3, 4usize..40),
            radius in 0usize..12,
            full in any::<bool>(),
            k in 1usize..4,
            seed_values in windows(40, 12, 4),
            query_values in windows(1, 12, 4),
        ) {
            let n = length * channels;
            let train = seed_values[..count * n].to_vec();
            let labels: Vec<u16> = (0..count).map(|i| (i % 3) as u16).collect();
            let band = if full { Band::Full } else { Band::SakoeChiba { radius } };
            let knn = DtwKnn::new(train, labels, (length, channels), 3, k.min(count), band).unwrap();
            let query = &query_values[..n];
            let expected = knn.neighbours_brute_force(query);
            let (found, _) = knn.neighbours(query);
            prop_assert_eq!(&found, &expected);
            prop_assert_eq!(&knn.neighbours_parallel(query), &expected);
        }
    }
}
