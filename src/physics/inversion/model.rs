//! The residual model: a station's geometry made once, the readings it predicts for dipoles,
//! Δh and a (drifting) background, its Jacobian, and the normal equations' sums by blocks
//! (many stations, few parameters). Units: positions m, moments A·m², fields T; residuals nT
//! (whitened: unitless).

use nalgebra::{DMatrix, DVector, SMatrix, SVector};
use rayon::prelude::*;

use crate::physics::dipole::Dipole;
use crate::physics::fit::{
    FitOutcome, Residuals, least_squares, least_squares_normal, normal_equations_from_jacobian,
};
use crate::physics::gradiometer::{CrossGradiometer, Pose, Readings};
use crate::physics::noise::Mat12;
use crate::physics::{Mat3, NT_PER_T, Vec3};

/// One station's geometry, computed once: per sensor C_k Rᵀ (world field to reading; Rᵀ for
/// ideal sensors), the sensors' world positions (offsets included, Δh = 0) and R x̂, the
/// direction s1 moves when Δh grows.
pub(super) struct Station {
    pub(super) rt: [Mat3; 4],
    pub(super) sensors: [Vec3; 4],
    arm1: Vec3,
}

/// From this many sources a fit's normal equations leave out the columns of a source at the
/// stations it does not reach ([`SourceProblem::reaches`]).
pub(crate) const SPARSE_FROM: usize = 4;

/// How far a source's columns reach in the normal equations of a fit of many sources, in its
/// depths below the station, horizontally.
pub(crate) const COLUMN_DEPTHS: f64 = 6.0;

/// The residual model shared by nonlinear localisation and blind calibration. Parameter
/// layout: position (3), moment (3), then Δh (1) if `fit_delta_h`, then B0 (3) if fitted.
pub(crate) struct SourceProblem<'a> {
    pub(super) stations: Vec<Station>,
    pub(super) readings: &'a [Readings],
    /// b_k, T (none for ideal sensors).
    pub(super) biases: Option<[Vec3; 4]>,
    pub(super) background: Vec3,
    pub(super) fit_delta_h: bool,
    pub(super) fit_background: bool,
    /// Each station's time less the reference time (the background B0 is the one at the
    /// reference time), when the background drifts linearly: B0 + t_i Ḃ0.
    pub(super) times: Option<&'a [f64]>,
    /// Ḃ0 (T per unit of time), its starting value when it is fitted (`times` given).
    pub(super) drift: Vec3,
    /// L⁻¹ of each station's Σ (1/nT), or of one Σ for all: the residuals are whitened.
    pub(super) whiten: Option<std::borrow::Cow<'a, [Mat12]>>,
    /// Each station's B0 columns, whitened, and their product ([`Self::background_block`]),
    /// made with the whitening (none: made as the normal equations need them).
    pub(super) background_blocks: Vec<(SMatrix<f64, 12, 3>, Mat3)>,
    /// Solved on the normal equations ([`least_squares_normal`]): many stations, few
    /// parameters.
    pub(super) normal_equations: bool,
    /// How many dipoles: parameters 6s .. 6s + 6 are source s's position and moment.
    pub(super) sources: usize,
    /// The most Jacobians the normal equations' path makes.
    pub(super) max_iterations: usize,
    /// A Gauss–Newton step smaller than this (squared standard errors), taken, ends the
    /// normal equations' path ([`Residuals::settle`]).
    pub(super) settle: Option<f64>,
}

impl<'a> SourceProblem<'a> {
    pub(crate) fn new(
        gradiometer: &CrossGradiometer,
        poses: &[Pose],
        readings: &'a [Readings],
        background: Vec3,
        fit_delta_h: bool,
        fit_background: bool,
    ) -> Self {
        let stations = poses
            .iter()
            .map(|p| {
                let rot = p.rotation();
                let rt = rot.transpose();
                Station {
                    rt: match gradiometer.response() {
                        Some(resp) => std::array::from_fn(|k| resp.gain(k) * rt),
                        None => [rt; 4],
                    },
                    sensors: gradiometer.sensor_positions_rotated(p, &rot),
                    arm1: rot.column(0).into(),
                }
            })
            .collect();
        Self {
            stations,
            readings,
            biases: gradiometer.response().map(|resp| *resp.biases()),
            background,
            fit_delta_h,
            fit_background,
            times: None,
            drift: Vec3::zeros(),
            whiten: None,
            background_blocks: Vec::new(),
            normal_equations: false,
            sources: 1,
            max_iterations: 200,
            settle: None,
        }
    }

    /// The same problem with `n` dipoles (at least one), each with its six parameters, their
    /// fields summed.
    pub(crate) fn with_sources(mut self, n: usize) -> Self {
        self.sources = n.max(1);
        self
    }

    /// Source `s` at `x`.
    pub(super) fn dipole(x: &DVector<f64>, s: usize) -> Dipole {
        let i = 6 * s;
        Dipole::new(
            Vec3::new(x[i], x[i + 1], x[i + 2]),
            Vec3::new(x[i + 3], x[i + 4], x[i + 5]),
        )
    }

    /// Minimise from `x0`, σ in the residuals' units if known, on the path the problem is set
    /// to.
    pub(super) fn minimize(&self, x0: DVector<f64>, sigma: Option<f64>) -> FitOutcome {
        if self.normal_equations {
            least_squares_normal(self, x0, sigma)
        } else {
            least_squares(self, x0, sigma)
        }
    }

    /// The same problem with a linearly drifting background fitted too: station `i` at time
    /// `times[i]` (relative to the time of the fitted B0) sees B0 + `times[i]` Ḃ0, Ḃ0 started
    /// from `initial`. Three more parameters, after B0.
    pub(crate) fn with_drift(mut self, times: &'a [f64], initial: Vec3) -> Self {
        self.times = Some(times);
        self.drift = initial;
        self
    }

    pub(super) fn fit_drift(&self) -> bool {
        self.fit_background && self.times.is_some()
    }

    /// The background at station `i`, T, world.
    pub(super) fn background_at(&self, i: usize, bg: &Vec3, drift: &Vec3) -> Vec3 {
        match self.times {
            Some(t) => bg + drift * t[i],
            None => *bg,
        }
    }

    /// The whitening of station `i`'s twelve rows, if any.
    pub(super) fn whitener(&self, i: usize) -> Option<&Mat12> {
        self.whiten.as_ref().map(|w| &w[i.min(w.len() - 1)])
    }

    /// The residuals at `x`, nT, before any whitening.
    pub(super) fn raw_residuals(&self, x: &DVector<f64>, out: &mut DVector<f64>) {
        let (d, dh, bg) = self.unpack(x);
        let drift = self.unpack_drift(x);
        let others: Vec<Dipole> = (1..self.sources).map(|s| Self::dipole(x, s)).collect();
        for (i, (st, r)) in self.stations.iter().zip(self.readings).enumerate() {
            let bg = self.background_at(i, &bg, &drift);
            for (k, reading) in r.iter().enumerate() {
                let p = Self::sensor(st, k, dh);
                let mut field = d.field(&p);
                for o in &others {
                    field += o.field(&p);
                }
                let mut b = st.rt[k] * (field + bg);
                if let Some(biases) = &self.biases {
                    b += biases[k];
                }
                out.fixed_rows_mut::<3>(12 * i + 3 * k)
                    .copy_from(&((reading - b) * NT_PER_T));
            }
        }
    }

    pub(super) fn bg_index(&self) -> usize {
        6 * self.sources + usize::from(self.fit_delta_h)
    }

    /// The first source, Δh and the background at `x`.
    pub(crate) fn unpack(&self, x: &DVector<f64>) -> (Dipole, f64, Vec3) {
        let d = Self::dipole(x, 0);
        let dh = if self.fit_delta_h {
            x[6 * self.sources]
        } else {
            0.0
        };
        let bg = if self.fit_background {
            let i = self.bg_index();
            Vec3::new(x[i], x[i + 1], x[i + 2])
        } else {
            self.background
        };
        (d, dh, bg)
    }

    /// Ḃ0 at `x` (the starting value when it is not fitted).
    pub(super) fn unpack_drift(&self, x: &DVector<f64>) -> Vec3 {
        if self.fit_drift() {
            let i = self.bg_index() + 3;
            Vec3::new(x[i], x[i + 1], x[i + 2])
        } else {
            self.drift
        }
    }

    pub(super) fn sensor(st: &Station, k: usize, dh: f64) -> Vec3 {
        if k == 0 {
            st.sensors[0] + st.arm1 * dh
        } else {
            st.sensors[k]
        }
    }

    pub(crate) fn start_vector(&self, start: &Dipole, delta_h: f64) -> DVector<f64> {
        self.start_vector_of(std::slice::from_ref(start), delta_h)
    }

    /// The parameters started from `starts` (one per source), Δh, and the background and
    /// drift the problem was made with.
    pub(crate) fn start_vector_of(&self, starts: &[Dipole], delta_h: f64) -> DVector<f64> {
        let mut x: Vec<f64> = starts
            .iter()
            .flat_map(|d| d.position.iter().chain(d.moment.iter()).copied())
            .collect();
        if self.fit_delta_h {
            x.push(delta_h);
        }
        if self.fit_background {
            x.extend(self.background.iter());
        }
        if self.fit_drift() {
            x.extend(self.drift.iter());
        }
        DVector::from_vec(x)
    }
}

/// The normal equations' sums of [`SourceProblem`] over some stations, by blocks: source s
/// against source t (t ≥ s) at s·n + t, the sources against B0 and Ḃ0, B0 and Ḃ0 themselves,
/// and the gradient's parts; with the station's scratch blocks.
pub(super) struct Normal {
    pub(super) a_ss: Vec<SMatrix<f64, 6, 6>>,
    pub(super) a_sb: Vec<SMatrix<f64, 6, 3>>,
    pub(super) a_sd: Vec<SMatrix<f64, 6, 3>>,
    pub(super) g_s: Vec<SVector<f64, 6>>,
    pub(super) a_bb: Mat3,
    pub(super) a_bd: Mat3,
    pub(super) a_dd: Mat3,
    pub(super) g_b: Vec3,
    pub(super) g_d: Vec3,
    pub(super) js: Vec<SMatrix<f64, 12, 6>>,
    pub(super) jst: Vec<SMatrix<f64, 6, 12>>,
    /// The sources whose columns the station has ([`SourceProblem::reaches`]).
    pub(super) active: Vec<usize>,
}

impl Normal {
    pub(super) fn new(ns: usize) -> Self {
        Self {
            a_ss: vec![SMatrix::zeros(); ns * ns],
            a_sb: vec![SMatrix::zeros(); ns],
            a_sd: vec![SMatrix::zeros(); ns],
            g_s: vec![SVector::zeros(); ns],
            a_bb: Mat3::zeros(),
            a_bd: Mat3::zeros(),
            a_dd: Mat3::zeros(),
            g_b: Vec3::zeros(),
            g_d: Vec3::zeros(),
            js: vec![SMatrix::zeros(); ns],
            jst: vec![SMatrix::zeros(); ns],
            active: Vec::with_capacity(ns),
        }
    }

    /// `other`'s sums added to these.
    pub(super) fn merge(&mut self, other: &Normal) {
        for (a, b) in self.a_ss.iter_mut().zip(&other.a_ss) {
            *a += b;
        }
        for (a, b) in self.a_sb.iter_mut().zip(&other.a_sb) {
            *a += b;
        }
        for (a, b) in self.a_sd.iter_mut().zip(&other.a_sd) {
            *a += b;
        }
        for (a, b) in self.g_s.iter_mut().zip(&other.g_s) {
            *a += b;
        }
        self.a_bb += other.a_bb;
        self.a_bd += other.a_bd;
        self.a_dd += other.a_dd;
        self.g_b += other.g_b;
        self.g_d += other.g_d;
    }
}

impl<'a> SourceProblem<'a> {
    /// Station `i`'s columns of B0 (12 × 3: −C_k Rᵀ per sensor, nT/T), whitened, and their
    /// product with themselves: the same at every x.
    pub(super) fn background_block(&self, i: usize) -> (SMatrix<f64, 12, 3>, Mat3) {
        let st = &self.stations[i];
        let mut jb = SMatrix::<f64, 12, 3>::zeros();
        for k in 0..4 {
            jb.fixed_view_mut::<3, 3>(3 * k, 0)
                .copy_from(&(st.rt[k] * -NT_PER_T));
        }
        if let Some(w) = self.whitener(i) {
            jb = w * jb;
        }
        (jb, jb.transpose() * jb)
    }

    /// The residuals whitened by `factors` (L⁻¹ of each station's Σ, 1/nT, or one for all),
    /// with B0's whitened columns made once for the normal equations.
    pub(super) fn whitened_by(&mut self, factors: std::borrow::Cow<'a, [Mat12]>) {
        self.whiten = Some(factors);
        self.background_blocks = if self.fit_background {
            (0..self.stations.len())
                .map(|i| self.background_block(i))
                .collect()
        } else {
            Vec::new()
        };
    }

    /// Whether source `d`'s columns are kept at station `st` in the normal equations of a fit
    /// of `ns` sources: always below [`SPARSE_FROM`] sources; from there, when the station's
    /// centre is within [`COLUMN_DEPTHS`] of the source's depth below it, or of `floor` (m)
    /// where that is more, horizontally (or the source is not below it). A dipole's moment
    /// columns fall as r⁻³ and its position's as r⁻⁴, so the stations past 6 depths hold
    /// (1 + 36)⁻² ≈ 0.07 % of what the survey says of its moment and less of its position:
    /// the fit's step and covariance are those of the full problem to that fraction, while a
    /// station's cost falls from the square of the group's sources to that of the few near
    /// it. The floor (the sources' median depth, [`Self::column_floor`]) keeps the columns
    /// of a source gone near the sensors, which would otherwise reach no station and stall
    /// where its field is largest. The residuals keep every source.
    fn reaches(st: &Station, d: &Dipole, ns: usize, floor: f64) -> bool {
        if ns < SPARSE_FROM {
            return true;
        }
        let c = (st.sensors[0] + st.sensors[1] + st.sensors[2] + st.sensors[3]) * 0.25;
        let depth = (c.z - d.position.z).max(floor);
        let h2 = (c.x - d.position.x).powi(2) + (c.y - d.position.y).powi(2);
        // A NaN (a source gone astray) keeps its columns.
        !(depth > 0.0 && h2 > (COLUMN_DEPTHS * depth).powi(2))
    }

    /// The least depth a source's columns reach by ([`Self::reaches`]): the median of the
    /// sources' depths below the stations' mean height, m (0 when none is below).
    fn column_floor(&self, dipoles: &[Dipole]) -> f64 {
        let n = self.stations.len().max(1) as f64;
        let height = self
            .stations
            .iter()
            .map(|st| st.sensors.iter().map(|p| p.z).sum::<f64>() * 0.25)
            .sum::<f64>()
            / n;
        let mut depths: Vec<f64> = dipoles
            .iter()
            .map(|d| height - d.position.z)
            .filter(|d| d.is_finite())
            .collect();
        depths.sort_by(f64::total_cmp);
        depths.get(depths.len() / 2).map_or(0.0, |d| d.max(0.0))
    }

    /// Station `i`'s terms of the normal equations at the sources `dipoles`, residuals `r`:
    /// the columns of the sources that reach it ([`Self::reaches`]).
    pub(super) fn add_station(
        &self,
        i: usize,
        dipoles: &[Dipole],
        floor: f64,
        r: &DVector<f64>,
        drift: bool,
        acc: &mut Normal,
    ) {
        let ns = dipoles.len();
        let st = &self.stations[i];
        let Normal {
            js, jst, active, ..
        } = acc;
        active.clear();
        active.extend((0..ns).filter(|&s| Self::reaches(st, &dipoles[s], ns, floor)));
        for k in 0..4 {
            let p = st.sensors[k];
            let rt = &st.rt[k];
            for &s in active.iter() {
                let (j, d) = (&mut js[s], &dipoles[s]);
                let (_, grad) = d.field_and_gradient(&p);
                j.fixed_view_mut::<3, 3>(3 * k, 0)
                    .copy_from(&(rt * grad * NT_PER_T));
                j.fixed_view_mut::<3, 3>(3 * k, 3)
                    .copy_from(&(rt * Dipole::moment_kernel(&d.position, &p) * -NT_PER_T));
            }
        }
        if let Some(w) = self.whitener(i) {
            for &s in active.iter() {
                js[s] = w * js[s];
            }
        }
        let ri = r.fixed_rows::<12>(12 * i);
        for &s in active.iter() {
            jst[s] = js[s].transpose();
        }
        for (a, &s) in active.iter().enumerate() {
            acc.g_s[s] += acc.jst[s] * ri;
            for &t in &active[a..] {
                acc.a_ss[s * ns + t] += acc.jst[s] * acc.js[t];
            }
        }
        if self.fit_background {
            let (jb, bb) = match self.background_blocks.get(i) {
                Some(blocks) => *blocks,
                None => self.background_block(i),
            };
            let gb = jb.transpose() * ri;
            acc.a_bb += bb;
            acc.g_b += gb;
            let t = match (drift, self.times) {
                (true, Some(t)) => Some(t[i]),
                _ => None,
            };
            for &s in acc.active.iter() {
                let cross = acc.jst[s] * jb;
                acc.a_sb[s] += cross;
                if let Some(t) = t {
                    acc.a_sd[s] += cross * t;
                }
            }
            if let Some(t) = t {
                acc.a_bd += bb * t;
                acc.a_dd += bb * (t * t);
                acc.g_d += gb * t;
            }
        }
    }
}

impl Residuals for SourceProblem<'_> {
    fn n_params(&self) -> usize {
        6 * self.sources
            + usize::from(self.fit_delta_h)
            + 3 * usize::from(self.fit_background)
            + 3 * usize::from(self.fit_drift())
    }
    fn n_residuals(&self) -> usize {
        12 * self.stations.len()
    }
    fn max_iterations(&self) -> usize {
        self.max_iterations
    }
    fn settle(&self) -> Option<f64> {
        self.settle
    }
    fn residuals(&self, x: &DVector<f64>, out: &mut DVector<f64>) {
        self.raw_residuals(x, out);
        if self.whiten.is_some() {
            for i in 0..self.stations.len() {
                if let Some(w) = self.whitener(i) {
                    let white = w * out.fixed_rows::<12>(12 * i);
                    out.fixed_rows_mut::<12>(12 * i).copy_from(&white);
                }
            }
        }
    }
    fn jacobian(&self, x: &DVector<f64>, jac: &mut DMatrix<f64>) {
        let (_, dh, _) = self.unpack(x);
        let dipoles: Vec<Dipole> = (0..self.sources).map(|s| Self::dipole(x, s)).collect();
        let bi = self.bg_index();
        for (i, st) in self.stations.iter().enumerate() {
            for k in 0..4 {
                let p = Self::sensor(st, k, dh);
                let row = 12 * i + 3 * k;
                let rt = &st.rt[k];
                // residual = reading − C Rᵀ(Σ_s B_s(p) + B0) − b: ∂/∂position_s = +C Rᵀ G_s,
                // ∂/∂M_s = −C Rᵀ K_s, ∂/∂Δh = −C Rᵀ (Σ_s G_s) R x̂ (s1 only), ∂/∂B0 = −C Rᵀ,
                // ∂/∂Ḃ0 = −C Rᵀ t_i.
                let mut rtg_all = Mat3::zeros();
                for (s, d) in dipoles.iter().enumerate() {
                    let (_, g) = d.field_and_gradient(&p);
                    let rtg = rt * g;
                    jac.fixed_view_mut::<3, 3>(row, 6 * s)
                        .copy_from(&(rtg * NT_PER_T));
                    jac.fixed_view_mut::<3, 3>(row, 6 * s + 3)
                        .copy_from(&(rt * Dipole::moment_kernel(&d.position, &p) * -NT_PER_T));
                    rtg_all += rtg;
                }
                if self.fit_delta_h && k == 0 {
                    jac.fixed_view_mut::<3, 1>(row, 6 * self.sources)
                        .copy_from(&(rtg_all * st.arm1 * -NT_PER_T));
                }
                if self.fit_background {
                    jac.fixed_view_mut::<3, 3>(row, bi)
                        .copy_from(&(rt * -NT_PER_T));
                }
                if let (true, Some(t)) = (self.fit_drift(), self.times) {
                    jac.fixed_view_mut::<3, 3>(row, bi + 3)
                        .copy_from(&(rt * (-NT_PER_T * t[i])));
                }
            }
            if let Some(w) = self.whitener(i) {
                let n = jac.ncols();
                let white = w * jac.view((12 * i, 0), (12, n));
                jac.view_mut((12 * i, 0), (12, n)).copy_from(&white);
            }
        }
    }
    /// JᵀJ and Jᵀr station by station: each station's twelve rows of each source's position
    /// and moment columns (and of B0's, the same C_k Rᵀ at every x) whitened by its L⁻¹ as
    /// 12 × 6 and 12 × 3 blocks, Ḃ0's those of B0 times t_i, and the products of the blocks
    /// of every pair of sources — O(n²) a station where the m × n Jacobian and its product cost
    /// O(m n²) over heap matrices. Δh (blind calibration) takes the Jacobian's path.
    fn normal_equations(
        &self,
        x: &DVector<f64>,
        r: &DVector<f64>,
        a: &mut DMatrix<f64>,
        g: &mut DVector<f64>,
    ) -> bool {
        if self.fit_delta_h {
            return normal_equations_from_jacobian(self, x, r, a, g);
        }
        let ns = self.sources;
        let dipoles: Vec<Dipole> = (0..ns).map(|s| Self::dipole(x, s)).collect();
        let drift = self.fit_drift();
        let floor = if ns < SPARSE_FROM {
            0.0
        } else {
            self.column_floor(&dipoles)
        };
        // Runs of stations summed apart (in parallel for a large window) and then in order, so
        // that the sums do not depend on the threads.
        const NORMAL_RUN: usize = 512;
        let stations = self.stations.len();
        let sum = |from: usize| {
            let mut acc = Normal::new(ns);
            for i in from..(from + NORMAL_RUN).min(stations) {
                self.add_station(i, &dipoles, floor, r, drift, &mut acc);
            }
            acc
        };
        let runs: Vec<Normal> = if stations > 4 * NORMAL_RUN {
            (0..stations.div_ceil(NORMAL_RUN))
                .into_par_iter()
                .map(|k| sum(k * NORMAL_RUN))
                .collect()
        } else {
            (0..stations.div_ceil(NORMAL_RUN))
                .map(|k| sum(k * NORMAL_RUN))
                .collect()
        };
        let mut total = Normal::new(ns);
        for run in &runs {
            total.merge(run);
        }
        let Normal {
            a_ss,
            a_sb,
            a_sd,
            g_s,
            a_bb,
            a_bd,
            a_dd,
            g_b,
            g_d,
            ..
        } = total;
        let n = self.n_params();
        if a.shape() != (n, n) {
            *a = DMatrix::zeros(n, n);
        }
        if g.len() != n {
            *g = DVector::zeros(n);
        }
        let bi = 6 * ns;
        for s in 0..ns {
            g.fixed_rows_mut::<6>(6 * s).copy_from(&g_s[s]);
            for t in s..ns {
                let block = &a_ss[s * ns + t];
                a.fixed_view_mut::<6, 6>(6 * s, 6 * t).copy_from(block);
                a.fixed_view_mut::<6, 6>(6 * t, 6 * s)
                    .copy_from(&block.transpose());
            }
            if self.fit_background {
                a.fixed_view_mut::<6, 3>(6 * s, bi).copy_from(&a_sb[s]);
                a.fixed_view_mut::<3, 6>(bi, 6 * s)
                    .copy_from(&a_sb[s].transpose());
                if drift {
                    a.fixed_view_mut::<6, 3>(6 * s, bi + 3).copy_from(&a_sd[s]);
                    a.fixed_view_mut::<3, 6>(bi + 3, 6 * s)
                        .copy_from(&a_sd[s].transpose());
                }
            }
        }
        if self.fit_background {
            a.fixed_view_mut::<3, 3>(bi, bi).copy_from(&a_bb);
            g.fixed_rows_mut::<3>(bi).copy_from(&g_b);
            if drift {
                a.fixed_view_mut::<3, 3>(bi, bi + 3).copy_from(&a_bd);
                a.fixed_view_mut::<3, 3>(bi + 3, bi)
                    .copy_from(&a_bd.transpose());
                a.fixed_view_mut::<3, 3>(bi + 3, bi + 3).copy_from(&a_dd);
                g.fixed_rows_mut::<3>(bi + 3).copy_from(&g_d);
            }
        }
        a.iter().chain(g.iter()).all(|v| v.is_finite())
    }
}
