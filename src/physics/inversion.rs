//! Nonlinear localisation: fit a dipole's position and moment to the raw readings at the
//! sensors' real positions (offsets included), started from Euler — per sample, or jointly to
//! every sample of a survey, optionally with a uniform background field B0 as three more
//! parameters. The same residual model, with Δh as a seventh parameter, is the blind
//! calibration of [`crate::physics::calibration`].
//!
//! Model: reading_k = C_k Rᵀ (B_dipole(c + R(s_k + δ_k)) + B0) + b_k (T, sensor frame; C_k
//! and b_k the known sensor response, I and 0 for ideal sensors). Parameters are
//! world frame: position m, moment A·m², B0 T. Standard errors come from the Jacobian at the
//! solution, σ estimated from the residuals unless given.

use nalgebra::{DMatrix, DVector, SMatrix, SVector};

use rayon::prelude::*;

use super::dipole::Dipole;
use super::euler::{
    EulerError, FirstOrderCorrection, OffsetHandling, SourceEstimate, localize_euler,
};
use super::fit::{
    FitOutcome, Residuals, least_squares, least_squares_normal, normal_equations_from_jacobian,
};
use super::gradiometer::{CrossGradiometer, Pose, Readings};
use super::noise::{Mat12, SampleCovariance};
use super::{Mat3, PhysicsError, Vec3, check_finite};

/// How the joint fit treats the uniform background field (T, world).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BackgroundMode {
    /// Known: subtracted from every reading.
    Known(Vec3),
    /// Unknown: fitted as three more parameters, starting from the given value.
    Estimate { initial: Vec3 },
}

/// A fitted source with its uncertainties.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NonlinearFit {
    /// Position (m) and moment (A·m²), world.
    pub source: Dipole,
    pub position_std: [Option<f64>; 3],
    pub moment_std: [Option<f64>; 3],
    /// Covariance of the position, m², world (when every parameter is determined).
    pub position_covariance: Option<Mat3>,
    /// The reading σ behind the standard errors, T: the one given, or the residuals' own.
    pub sigma: Option<f64>,
    /// Degrees of freedom of σ when it was estimated from the residuals (the standard errors
    /// are then widened by √(ν/(ν − 2)), so that error/std has an RMS of 1 over draws).
    pub sigma_dof: Option<usize>,
    /// The background used (known) or fitted (T, world).
    pub background: Vec3,
    /// Standard errors of the fitted background (T); `None` when it was known.
    pub background_std: Option<[Option<f64>; 3]>,
    /// The fitted drift of the background, T per unit of time, world (a window fit with a
    /// linear drift).
    pub drift: Option<Vec3>,
    /// Its standard errors.
    pub drift_std: Option<[Option<f64>; 3]>,
    /// RMS of the reading residuals, T.
    pub residual_rms: f64,
    pub iterations: usize,
    pub converged: bool,
    /// χ² of the residuals under the known noise (Σ rᵀΣ⁻¹r, or RSS/σ² for white noise of a
    /// given σ); `None` when σ was estimated from the residuals.
    pub chi2: Option<f64>,
    /// Degrees of freedom of χ²: readings less parameters.
    pub dof: usize,
}

/// How the readings of a fit are weighted.
#[derive(Debug, Clone, Copy)]
pub enum Weights<'a> {
    /// Independent noise σ (T) on every reading, or (`None`) σ estimated from the residuals.
    Sigma(Option<f64>),
    /// Each sample's whole noise model Σ (one for every sample, or one for all): generalised
    /// least squares, r → L⁻¹ r with Σ = L Lᵀ.
    Noise(&'a [SampleCovariance]),
    /// The same, with each Σ's L⁻¹ (1/nT) already made by [`inverse_factors`] (a window fit
    /// shares its samples' with its neighbours'); `sigma` (T) is the model's white σ.
    Whitened { factors: &'a [Mat12], sigma: f64 },
}

impl From<Option<f64>> for Weights<'_> {
    fn from(sigma: Option<f64>) -> Self {
        Weights::Sigma(sigma)
    }
}

/// L⁻¹ (1/nT) of each sample's Σ = L Lᵀ (nT²): what whitens its twelve residuals (nT).
/// `None` when a Σ is not positive definite.
pub fn inverse_factors(noise: &[SampleCovariance]) -> Option<Vec<Mat12>> {
    noise.iter().map(inverse_factor).collect()
}

/// L⁻¹ (1/nT) of one sample's Σ = L Lᵀ (nT²); `None` when Σ is not positive definite.
pub fn inverse_factor(noise: &SampleCovariance) -> Option<Mat12> {
    let dense = noise.dense() * (NT * NT);
    let l = nalgebra::Cholesky::new(dense)?.l();
    l.solve_lower_triangular(&Mat12::identity())
}

/// [`inverse_factors`] as the blocks of a [`Whitened`](super::fit::Whitened) problem.
pub(crate) fn whitening_blocks(noise: &[SampleCovariance]) -> Option<Vec<DMatrix<f64>>> {
    Some(
        inverse_factors(noise)?
            .iter()
            .map(|w| DMatrix::from_column_slice(12, 12, w.as_slice()))
            .collect(),
    )
}

const NT: f64 = 1e9;

/// One station's geometry, computed once: per sensor C_k Rᵀ (world field to reading; Rᵀ for
/// ideal sensors), the sensors' world positions (offsets included, Δh = 0) and R x̂, the
/// direction s1 moves when Δh grows.
struct Station {
    rt: [Mat3; 4],
    sensors: [Vec3; 4],
    arm1: Vec3,
}

/// The residual model shared by nonlinear localisation and blind calibration. Parameter
/// layout: position (3), moment (3), then Δh (1) if `fit_delta_h`, then B0 (3) if fitted.
pub(crate) struct SourceProblem<'a> {
    stations: Vec<Station>,
    readings: &'a [Readings],
    /// b_k, T (none for ideal sensors).
    biases: Option<[Vec3; 4]>,
    background: Vec3,
    fit_delta_h: bool,
    fit_background: bool,
    /// Each station's time less the reference time (the background B0 is the one at the
    /// reference time), when the background drifts linearly: B0 + t_i Ḃ0.
    times: Option<&'a [f64]>,
    /// Ḃ0 (T per unit of time), its starting value when it is fitted (`times` given).
    drift: Vec3,
    /// L⁻¹ of each station's Σ (1/nT), or of one Σ for all: the residuals are whitened.
    whiten: Option<std::borrow::Cow<'a, [Mat12]>>,
    /// Each station's B0 columns, whitened, and their product ([`Self::background_block`]),
    /// made with the whitening (none: made as the normal equations need them).
    background_blocks: Vec<(SMatrix<f64, 12, 3>, Mat3)>,
    /// Solved on the normal equations ([`least_squares_normal`]): many stations, few
    /// parameters.
    normal_equations: bool,
    /// How many dipoles: parameters 6s .. 6s + 6 are source s's position and moment.
    sources: usize,
    /// The most Jacobians the normal equations' path makes.
    max_iterations: usize,
    /// A Gauss–Newton step smaller than this (squared standard errors), taken, ends the
    /// normal equations' path ([`Residuals::settle`]).
    settle: Option<f64>,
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
    fn dipole(x: &DVector<f64>, s: usize) -> Dipole {
        let i = 6 * s;
        Dipole::new(
            Vec3::new(x[i], x[i + 1], x[i + 2]),
            Vec3::new(x[i + 3], x[i + 4], x[i + 5]),
        )
    }

    /// Minimise from `x0`, σ in the residuals' units if known, on the path the problem is set
    /// to.
    fn minimize(&self, x0: DVector<f64>, sigma: Option<f64>) -> FitOutcome {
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

    fn fit_drift(&self) -> bool {
        self.fit_background && self.times.is_some()
    }

    /// The background at station `i`, T, world.
    fn background_at(&self, i: usize, bg: &Vec3, drift: &Vec3) -> Vec3 {
        match self.times {
            Some(t) => bg + drift * t[i],
            None => *bg,
        }
    }

    /// The whitening of station `i`'s twelve rows, if any.
    fn whitener(&self, i: usize) -> Option<&Mat12> {
        self.whiten.as_ref().map(|w| &w[i.min(w.len() - 1)])
    }

    /// The residuals at `x`, nT, before any whitening.
    fn raw_residuals(&self, x: &DVector<f64>, out: &mut DVector<f64>) {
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
                    .copy_from(&((reading - b) * NT));
            }
        }
    }

    fn bg_index(&self) -> usize {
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
    fn unpack_drift(&self, x: &DVector<f64>) -> Vec3 {
        if self.fit_drift() {
            let i = self.bg_index() + 3;
            Vec3::new(x[i], x[i + 1], x[i + 2])
        } else {
            self.drift
        }
    }

    fn sensor(st: &Station, k: usize, dh: f64) -> Vec3 {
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
struct Normal {
    a_ss: Vec<SMatrix<f64, 6, 6>>,
    a_sb: Vec<SMatrix<f64, 6, 3>>,
    a_sd: Vec<SMatrix<f64, 6, 3>>,
    g_s: Vec<SVector<f64, 6>>,
    a_bb: Mat3,
    a_bd: Mat3,
    a_dd: Mat3,
    g_b: Vec3,
    g_d: Vec3,
    js: Vec<SMatrix<f64, 12, 6>>,
    jst: Vec<SMatrix<f64, 6, 12>>,
}

impl Normal {
    fn new(ns: usize) -> Self {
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
        }
    }

    /// `other`'s sums added to these.
    fn merge(&mut self, other: &Normal) {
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
    fn background_block(&self, i: usize) -> (SMatrix<f64, 12, 3>, Mat3) {
        let st = &self.stations[i];
        let mut jb = SMatrix::<f64, 12, 3>::zeros();
        for k in 0..4 {
            jb.fixed_view_mut::<3, 3>(3 * k, 0)
                .copy_from(&(st.rt[k] * -NT));
        }
        if let Some(w) = self.whitener(i) {
            jb = w * jb;
        }
        (jb, jb.transpose() * jb)
    }

    /// The residuals whitened by `factors` (L⁻¹ of each station's Σ, 1/nT, or one for all),
    /// with B0's whitened columns made once for the normal equations.
    fn whitened_by(&mut self, factors: std::borrow::Cow<'a, [Mat12]>) {
        self.whiten = Some(factors);
        self.background_blocks = if self.fit_background {
            (0..self.stations.len())
                .map(|i| self.background_block(i))
                .collect()
        } else {
            Vec::new()
        };
    }

    /// Station `i`'s terms of the normal equations at the sources `dipoles`, residuals `r`.
    fn add_station(
        &self,
        i: usize,
        dipoles: &[Dipole],
        r: &DVector<f64>,
        drift: bool,
        acc: &mut Normal,
    ) {
        let ns = dipoles.len();
        let st = &self.stations[i];
        let Normal { js, jst, .. } = acc;
        for k in 0..4 {
            let p = st.sensors[k];
            let rt = &st.rt[k];
            for (j, d) in js.iter_mut().zip(dipoles) {
                let (_, grad) = d.field_and_gradient(&p);
                j.fixed_view_mut::<3, 3>(3 * k, 0)
                    .copy_from(&(rt * grad * NT));
                j.fixed_view_mut::<3, 3>(3 * k, 3)
                    .copy_from(&(rt * Dipole::moment_kernel(&d.position, &p) * -NT));
            }
        }
        if let Some(w) = self.whitener(i) {
            for j in js.iter_mut() {
                *j = w * *j;
            }
        }
        let ri = r.fixed_rows::<12>(12 * i);
        for (t, j) in jst.iter_mut().zip(js.iter()) {
            *t = j.transpose();
        }
        for s in 0..ns {
            acc.g_s[s] += acc.jst[s] * ri;
            for t in s..ns {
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
            for s in 0..ns {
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
                        .copy_from(&(rtg * NT));
                    jac.fixed_view_mut::<3, 3>(row, 6 * s + 3)
                        .copy_from(&(rt * Dipole::moment_kernel(&d.position, &p) * -NT));
                    rtg_all += rtg;
                }
                if self.fit_delta_h && k == 0 {
                    jac.fixed_view_mut::<3, 1>(row, 6 * self.sources)
                        .copy_from(&(rtg_all * st.arm1 * -NT));
                }
                if self.fit_background {
                    jac.fixed_view_mut::<3, 3>(row, bi).copy_from(&(rt * -NT));
                }
                if let (true, Some(t)) = (self.fit_drift(), self.times) {
                    jac.fixed_view_mut::<3, 3>(row, bi + 3)
                        .copy_from(&(rt * (-NT * t[i])));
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
        // Runs of stations summed apart (in parallel for a large window) and then in order, so
        // that the sums do not depend on the threads.
        const RUN: usize = 512;
        let stations = self.stations.len();
        let sum = |from: usize| {
            let mut acc = Normal::new(ns);
            for i in from..(from + RUN).min(stations) {
                self.add_station(i, &dipoles, r, drift, &mut acc);
            }
            acc
        };
        let runs: Vec<Normal> = if stations > 4 * RUN {
            (0..stations.div_ceil(RUN))
                .into_par_iter()
                .map(|k| sum(k * RUN))
                .collect()
        } else {
            (0..stations.div_ceil(RUN)).map(|k| sum(k * RUN)).collect()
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

/// Solve `problem` from `x0` weighted by `weights`, into the fit's answer.
fn solve_weighted(
    problem: SourceProblem<'_>,
    x0: DVector<f64>,
    weights: Weights<'_>,
) -> Result<NonlinearFit, PhysicsError> {
    solve_weighted_outcome(problem, x0, weights).map(|(fit, _)| fit)
}

/// [`solve_weighted`], with the minimiser's outcome (every parameter, its standard error and
/// the covariance).
fn solve_weighted_outcome(
    problem: SourceProblem<'_>,
    x0: DVector<f64>,
    weights: Weights<'_>,
) -> Result<(NonlinearFit, FitOutcome), PhysicsError> {
    let m = problem.n_residuals();
    let dof = m.saturating_sub(problem.n_params());
    match weights {
        Weights::Sigma(sigma) => {
            check_sigma(sigma)?;
            let out = problem.minimize(x0, sigma.map(|s| s * NT));
            let (d, _, bg) = problem.unpack(&out.x);
            let mut fit = to_fit(&problem, &out, d, bg);
            fit.chi2 = sigma.map(|s| {
                let z = out.residual_rms / (s * NT);
                z * z * m as f64
            });
            fit.dof = dof;
            Ok((fit, out))
        }
        Weights::Noise(noise) => {
            if noise.is_empty() || (noise.len() != 1 && noise.len() != problem.stations.len()) {
                return Err(PhysicsError::NoSamples);
            }
            let factors = inverse_factors(noise).ok_or(PhysicsError::InvalidSigma(f64::NAN))?;
            solve_whitened(
                problem,
                x0,
                std::borrow::Cow::Owned(factors),
                noise[0].sigma(),
            )
        }
        Weights::Whitened { factors, sigma } => {
            if factors.is_empty() || (factors.len() != 1 && factors.len() != problem.stations.len())
            {
                return Err(PhysicsError::NoSamples);
            }
            solve_whitened(problem, x0, std::borrow::Cow::Borrowed(factors), sigma)
        }
    }
}

/// Solve `problem` from `x0` with its residuals whitened by `factors` (L⁻¹ of each station's
/// Σ, 1/nT); `sigma` (T) is the noise model's white σ, reported.
fn solve_whitened<'a>(
    mut problem: SourceProblem<'a>,
    x0: DVector<f64>,
    factors: std::borrow::Cow<'a, [Mat12]>,
    sigma: f64,
) -> Result<(NonlinearFit, FitOutcome), PhysicsError> {
    let m = problem.n_residuals();
    let dof = m.saturating_sub(problem.n_params());
    problem.whitened_by(factors);
    // Whitened residuals have unit variance: σ = 1 in them.
    let out = problem.minimize(x0, Some(1.0));
    let (d, _, bg) = problem.unpack(&out.x);
    let mut fit = to_fit(&problem, &out, d, bg);
    let mut raw = DVector::zeros(m);
    problem.raw_residuals(&out.x, &mut raw);
    let rss = raw.norm_squared();
    fit.residual_rms = if rss.is_finite() {
        (rss / m as f64).sqrt() / NT
    } else {
        f64::INFINITY
    };
    fit.sigma = Some(sigma);
    fit.chi2 = Some(out.residual_rms * out.residual_rms * m as f64);
    fit.dof = dof;
    Ok((fit, out))
}

fn to_fit(problem: &SourceProblem<'_>, out: &FitOutcome, d: Dipole, bg: Vec3) -> NonlinearFit {
    let background_std = problem.fit_background.then(|| {
        let i = problem.bg_index();
        [out.std[i], out.std[i + 1], out.std[i + 2]]
    });
    let fit_drift = problem.fit_drift();
    let drift_std = fit_drift.then(|| {
        let i = problem.bg_index() + 3;
        [out.std[i], out.std[i + 1], out.std[i + 2]]
    });
    NonlinearFit {
        source: d,
        position_std: [out.std[0], out.std[1], out.std[2]],
        moment_std: [out.std[3], out.std[4], out.std[5]],
        position_covariance: out
            .covariance
            .as_ref()
            .map(|c| c.fixed_view::<3, 3>(0, 0).into()),
        sigma: out.sigma.map(|s| s / NT),
        sigma_dof: out.sigma_dof,
        background: bg,
        background_std,
        drift: fit_drift.then(|| problem.unpack_drift(&out.x)),
        drift_std,
        residual_rms: out.residual_rms / NT,
        iterations: out.iterations,
        converged: out.converged,
        chi2: None,
        dof: 0,
    }
}

fn check_inputs(
    poses: &[Pose],
    readings: &[Readings],
    background: &Vec3,
) -> Result<(), PhysicsError> {
    if poses.is_empty() || poses.len() != readings.len() {
        return Err(PhysicsError::NoSamples);
    }
    check_finite(background, "background")?;
    for (p, r) in poses.iter().zip(readings) {
        p.check()?;
        for b in r {
            check_finite(b, "reading")?;
        }
    }
    Ok(())
}

fn check_sigma(sigma: Option<f64>) -> Result<(), PhysicsError> {
    match sigma {
        Some(s) if !s.is_finite() || s <= 0.0 => Err(PhysicsError::InvalidSigma(s)),
        _ => Ok(()),
    }
}

/// Fit one sample's twelve readings (T, sensor frame) at `pose` from `start`, with a known
/// uniform `background` (T, world), weighted by `weights` (a reading σ, T, or the sample's
/// noise model).
pub fn fit_sample<'w>(
    gradiometer: &CrossGradiometer,
    pose: &Pose,
    readings: &Readings,
    background: &Vec3,
    start: &Dipole,
    weights: impl Into<Weights<'w>>,
) -> Result<NonlinearFit, PhysicsError> {
    check_inputs(
        std::slice::from_ref(pose),
        std::slice::from_ref(readings),
        background,
    )?;
    check_finite(&start.position, "start position")?;
    check_finite(&start.moment, "start moment")?;
    let samples = std::slice::from_ref(readings);
    let problem = SourceProblem::new(
        gradiometer,
        std::slice::from_ref(pose),
        samples,
        *background,
        false,
        false,
    );
    let x0 = problem.start_vector(start, 0.0);
    solve_weighted(problem, x0, weights.into())
}

/// Nonlinear localisation of one sample started from Euler with the first-order offset
/// correction. Euler's failure (a singular tensor) is returned as such.
pub fn localize_nonlinear(
    gradiometer: &CrossGradiometer,
    correction: &FirstOrderCorrection,
    pose: &Pose,
    readings: &Readings,
    background: &Vec3,
    sigma: Option<f64>,
) -> Result<(SourceEstimate, NonlinearFit), NonlinearError> {
    let euler = localize_euler(
        gradiometer,
        pose,
        readings,
        background,
        OffsetHandling::FirstOrder(correction),
    )?;
    let start = Dipole::new(euler.position, euler.moment);
    let fit = fit_sample(gradiometer, pose, readings, background, &start, sigma)?;
    Ok((euler, fit))
}

/// Why a nonlinear localisation gave no answer.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NonlinearError {
    #[error(transparent)]
    Euler(#[from] EulerError),
    #[error(transparent)]
    Input(#[from] PhysicsError),
}

/// Component-wise median of the Euler estimates of a survey (first-order corrected): a robust
/// starting point for the joint fit. `None` if Euler fails everywhere.
pub fn median_euler_start(
    gradiometer: &CrossGradiometer,
    poses: &[Pose],
    readings: &[Readings],
    background: &Vec3,
) -> Result<Option<Dipole>, PhysicsError> {
    let corr = FirstOrderCorrection::new(gradiometer)?;
    let est: Vec<SourceEstimate> = poses
        .iter()
        .zip(readings)
        .filter_map(|(p, r)| {
            localize_euler(
                gradiometer,
                p,
                r,
                background,
                OffsetHandling::FirstOrder(&corr),
            )
            .ok()
        })
        .collect();
    if est.is_empty() {
        return Ok(None);
    }
    let median = |f: &dyn Fn(&SourceEstimate) -> f64| {
        let mut v: Vec<f64> = est.iter().map(f).collect();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    Ok(Some(Dipole::new(
        Vec3::new(
            median(&|e| e.position.x),
            median(&|e| e.position.y),
            median(&|e| e.position.z),
        ),
        Vec3::new(
            median(&|e| e.moment.x),
            median(&|e| e.moment.y),
            median(&|e| e.moment.z),
        ),
    )))
}

/// Euler deconvolution with an unknown uniform background, over a whole survey: the
/// structural-index-3 Euler equation G (c − s) = −3 (B − B0) is linear in the source position s
/// and B0 (world frame), three equations a station, solved by least squares. The moment is then
/// the median of Eq 6 on the anomaly B − B0. Returns (source, B0), or `None` when the stations do
/// not determine them (fewer than two usable stations, or a singular system).
pub fn euler_background_start(
    gradiometer: &CrossGradiometer,
    poses: &[Pose],
    readings: &[Readings],
) -> Result<Option<(Dipole, Vec3)>, PhysicsError> {
    let corr = FirstOrderCorrection::new(gradiometer)?;
    let mut ata = nalgebra::Matrix6::<f64>::zeros();
    let mut atb = nalgebra::Vector6::<f64>::zeros();
    let mut world = Vec::with_capacity(poses.len());
    for (p, r) in poses.iter().zip(readings) {
        let (t, b) = corr.apply(&gradiometer.undo_response(r));
        let rot = p.rotation();
        let gw = rot * t * rot.transpose();
        let bw = rot * b;
        if !gw.iter().chain(bw.iter()).all(|v| v.is_finite()) {
            continue;
        }
        // G s + 3 B0 = G c + 3 B: rows [G | 3I], one station's three equations.
        let rhs = gw * p.centre + bw * 3.0;
        let mut a = nalgebra::Matrix3x6::<f64>::zeros();
        a.fixed_view_mut::<3, 3>(0, 0).copy_from(&gw);
        a.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(Mat3::identity() * 3.0));
        ata += a.transpose() * a;
        atb += a.transpose() * rhs;
        world.push((p.centre, bw));
    }
    if world.len() < 2 {
        return Ok(None);
    }
    // Column scaling before the solve: the position block is ~‖G‖², the B0 block ~9.
    let d = nalgebra::Vector6::from_fn(|i, _| ata[(i, i)].sqrt());
    if d.iter().any(|v| *v == 0.0 || !v.is_finite()) {
        return Ok(None);
    }
    let dinv = nalgebra::Matrix6::from_diagonal(&d.map(|v| 1.0 / v));
    let Some(sol) = (dinv * ata * dinv).lu().solve(&(dinv * atb)) else {
        return Ok(None);
    };
    let x = dinv * sol;
    let s = Vec3::new(x[0], x[1], x[2]);
    let b0 = Vec3::new(x[3], x[4], x[5]);
    let mut m: Vec<Vec3> = world
        .iter()
        .map(|(c, bw)| super::euler::moment_from_field(&(c - s), &(bw - b0)))
        .filter(|m| m.iter().all(|v| v.is_finite()))
        .collect();
    if m.is_empty() || !s.iter().chain(b0.iter()).all(|v| v.is_finite()) {
        return Ok(None);
    }
    let mut med = Vec3::zeros();
    for i in 0..3 {
        m.sort_by(|a, b| a[i].total_cmp(&b[i]));
        med[i] = m[m.len() / 2][i];
    }
    Ok(Some((Dipole::new(s, med), b0)))
}

/// Joint fit of one source to every sample of a survey (readings T, sensor frame, at `poses`),
/// with the background known or fitted. Starts from `start`, or from the median Euler estimate.
pub fn fit_joint<'w>(
    gradiometer: &CrossGradiometer,
    poses: &[Pose],
    readings: &[Readings],
    background: BackgroundMode,
    start: Option<Dipole>,
    weights: impl Into<Weights<'w>>,
) -> Result<NonlinearFit, PhysicsError> {
    let weights = weights.into();
    let (bg0, fit_bg) = match background {
        BackgroundMode::Known(b) => (b, false),
        BackgroundMode::Estimate { initial } => (initial, true),
    };
    check_inputs(poses, readings, &bg0)?;
    if let Weights::Sigma(sigma) = weights {
        check_sigma(sigma)?;
    }
    let start = match (start, fit_bg) {
        (Some(s), _) => s,
        (None, false) => median_euler_start(gradiometer, poses, readings, &bg0)?.ok_or(
            PhysicsError::BadStart("Euler fails on every sample (singular tensor)"),
        )?,
        (None, true) => {
            let (s, b) = euler_background_start(gradiometer, poses, readings)?.ok_or(
                PhysicsError::BadStart("the survey does not determine a source and a background"),
            )?;
            return fit_joint(
                gradiometer,
                poses,
                readings,
                BackgroundMode::Estimate { initial: b },
                Some(s),
                weights,
            );
        }
    };
    check_finite(&start.position, "start position")?;
    check_finite(&start.moment, "start moment")?;
    let problem = SourceProblem::new(gradiometer, poses, readings, bg0, false, fit_bg);
    let x0 = problem.start_vector(&start, 0.0);
    solve_weighted(problem, x0, weights)
}

/// The fit of one source and the uniform background to a window of samples (readings T,
/// sensor frame, at `poses`): position (m), moment (A·m²) and B0 (T, world) at the reference
/// time and, with `drift` (its start, T per unit of time), Ḃ0, the station at `times[i]`
/// (relative to the reference time, the same unit) seeing B0 + `times[i]` Ḃ0. Started from
/// `start` and `background`; weighted by `weights`.
#[allow(clippy::too_many_arguments)]
pub fn fit_window<'w>(
    gradiometer: &CrossGradiometer,
    poses: &[Pose],
    readings: &[Readings],
    times: &[f64],
    start: &Dipole,
    background: Vec3,
    drift: Option<Vec3>,
    weights: impl Into<Weights<'w>>,
) -> Result<NonlinearFit, PhysicsError> {
    fit_sources(
        gradiometer,
        poses,
        readings,
        times,
        std::slice::from_ref(start),
        background,
        drift,
        weights,
    )
    .map(|(fit, _)| fit)
}

/// One source of a fit of several: its position (m) and moment (A·m²), world, their standard
/// errors and the position's covariance (m², when every parameter is determined).
#[derive(Debug, Clone, PartialEq)]
pub struct SourceFit {
    pub source: Dipole,
    pub position_std: [Option<f64>; 3],
    pub moment_std: [Option<f64>; 3],
    pub position_covariance: Option<Mat3>,
}

/// The most Jacobians of [`fit_sources`]: a fit that is still moving then (two sources
/// trading their moments along a flat valley, one a flank of the other) stops, not converged,
/// and its caller fits again from there or takes the weak source out.
pub const FIT_SOURCES_ITERATIONS: usize = 12;

/// [`fit_sources`] ends with one Gauss–Newton step once that step would move its parameters by
/// less than their standard errors (gᵀ(JᵀΣ⁻¹J)⁻¹g ≤ 1, the fit's Newton decrement): what it
/// leaves is of the second order in that step (a thousandth of a standard error in
/// `a_settled_fit_is_the_converged_fit`).
pub const FIT_SOURCES_SETTLE: f64 = 1.0;

/// [`fit_window`] with several sources, their fields summed: the readings of samples from any
/// lines at `poses` (`times[i]` relative to the reference time), a dipole started from each
/// of `starts`, the background (and its drift) shared. The fit's shared answer — background,
/// drift, χ², iterations; its `source` is the first's — and each source's.
#[allow(clippy::too_many_arguments)]
pub fn fit_sources<'w>(
    gradiometer: &CrossGradiometer,
    poses: &[Pose],
    readings: &[Readings],
    times: &[f64],
    starts: &[Dipole],
    background: Vec3,
    drift: Option<Vec3>,
    weights: impl Into<Weights<'w>>,
) -> Result<(NonlinearFit, Vec<SourceFit>), PhysicsError> {
    let weights = weights.into();
    check_inputs(poses, readings, &background)?;
    if starts.is_empty() || times.len() != poses.len() || !times.iter().all(|t| t.is_finite()) {
        return Err(PhysicsError::NoSamples);
    }
    if let Weights::Sigma(sigma) = weights {
        check_sigma(sigma)?;
    }
    for start in starts {
        check_finite(&start.position, "start position")?;
        check_finite(&start.moment, "start moment")?;
    }
    let mut problem = SourceProblem::new(gradiometer, poses, readings, background, false, true)
        .with_sources(starts.len());
    problem.normal_equations = true;
    problem.max_iterations = FIT_SOURCES_ITERATIONS;
    problem.settle = Some(FIT_SOURCES_SETTLE);
    if let Some(rate) = drift {
        check_finite(&rate, "start drift")?;
        problem = problem.with_drift(times, rate);
    }
    let x0 = problem.start_vector_of(starts, 0.0);
    let (fit, out) = solve_weighted_outcome(problem, x0, weights)?;
    let sources = (0..starts.len())
        .map(|s| {
            let i = 6 * s;
            SourceFit {
                source: SourceProblem::dipole(&out.x, s),
                position_std: [out.std[i], out.std[i + 1], out.std[i + 2]],
                moment_std: [out.std[i + 3], out.std[i + 4], out.std[i + 5]],
                position_covariance: out
                    .covariance
                    .as_ref()
                    .map(|c| c.fixed_view::<3, 3>(i, i).into()),
            }
        })
        .collect();
    Ok((fit, sources))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::dipole::FieldModel;
    use crate::physics::gradiometer::{real_instrument, real_response};
    use crate::physics::survey::{Noise, line_stations, simulate};

    fn source() -> Dipole {
        Dipole::new(Vec3::zeros(), Vec3::new(4.5e7, 1e5, 1e6))
    }

    fn line() -> Vec<Pose> {
        line_stations(
            Vec3::new(-300.0, 20.0, 100.0),
            Vec3::new(300.0, 20.0, 100.0),
            100,
            0.0,
        )
        .unwrap()
    }

    fn per_sample_max_error(g: &CrossGradiometer, model: &FieldModel, noise: Option<Noise>) -> f64 {
        let st = line();
        let r = simulate(g, model, &st, noise).unwrap();
        let corr = FirstOrderCorrection::new(g).unwrap();
        st.iter()
            .zip(&r)
            .map(|(p, rd)| {
                let (_, fit) =
                    localize_nonlinear(g, &corr, p, rd, &model.background, None).unwrap();
                assert!(fit.converged);
                (fit.source.position - source().position).norm()
            })
            .fold(0.0, f64::max)
    }

    #[test]
    fn nonlinear_fit_is_exact_noise_free() {
        let g = CrossGradiometer::nominal(0.5).unwrap();
        let m = per_sample_max_error(&g, &FieldModel::single(source()), None);
        assert!(m < 1e-6, "max error {m}");
    }

    #[test]
    fn nonlinear_fit_with_true_offsets_removes_delta_h() {
        let g = CrossGradiometer::with_delta_h(0.5, 0.005).unwrap();
        let m = per_sample_max_error(&g, &FieldModel::single(source()), None);
        assert!(m < 1e-6, "max error {m}");
    }

    /// Offsets on all four sensors, gains, biases, a background and a tilt that changes
    /// along the line, noise-free: the fit inside the full forward model is exact.
    #[test]
    fn nonlinear_fit_with_offsets_gains_biases_and_tilt() {
        let g = real_instrument();
        let model = FieldModel {
            dipoles: vec![source()],
            background: Vec3::new(2e-5, -3e-6, 4.5e-5),
        };
        let st: Vec<Pose> = line()
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let t = i as f64 * 0.1;
                Pose::with_attitude(p.centre, [20.0 * t.sin(), -15.0 * t.cos(), 10.0 * t])
            })
            .collect();
        let r = simulate(&g, &model, &st, None).unwrap();
        let corr = FirstOrderCorrection::new(&g).unwrap();
        let mut worst: f64 = 0.0;
        for (p, rd) in st.iter().zip(&r) {
            let (_, fit) = localize_nonlinear(&g, &corr, p, rd, &model.background, None).unwrap();
            assert!(fit.converged);
            worst = worst.max((fit.source.position - source().position).norm());
        }
        assert!(worst < 1e-5, "max error {worst} m");
        // The same readings with the response ignored: far off at some stations.
        let ideal = g.with_response(None);
        let corr = FirstOrderCorrection::new(&ideal).unwrap();
        let ignored = st
            .iter()
            .zip(&r)
            .filter_map(|(p, rd)| {
                localize_nonlinear(&ideal, &corr, p, rd, &model.background, None)
                    .ok()
                    .map(|(_, f)| (f.source.position - source().position).norm())
            })
            .fold(0.0, f64::max);
        assert!(
            ignored > 1.0,
            "ignoring the response costs only {ignored} m"
        );
    }

    #[test]
    fn nonlinear_fit_with_background_known() {
        let g = CrossGradiometer::nominal(0.5).unwrap();
        let model = FieldModel {
            dipoles: vec![source()],
            background: Vec3::new(2e-5, -3e-6, 4.5e-5),
        };
        let m = per_sample_max_error(&g, &model, None);
        assert!(m < 1e-6, "max error {m}");
    }

    #[test]
    fn joint_fit_is_millimetric_with_one_picotesla() {
        let g = CrossGradiometer::nominal(0.5).unwrap();
        let st = line();
        let model = FieldModel::single(source());
        let mut z2 = 0.0;
        let seeds = 10;
        for seed in 0..seeds {
            let r = simulate(&g, &model, &st, Some(Noise { sigma: 1e-12, seed })).unwrap();
            let fit = fit_joint(
                &g,
                &st,
                &r,
                BackgroundMode::Known(Vec3::zeros()),
                None,
                None,
            )
            .unwrap();
            assert!(fit.converged);
            let e = fit.source.position - source().position;
            assert!(e.norm() <= 1e-3, "seed {seed}: {e:?}");
            // Residual RMS is the noise σ.
            assert!(
                (fit.residual_rms / 1e-12 - 1.0).abs() < 0.1,
                "{}",
                fit.residual_rms
            );
            for i in 0..3 {
                z2 += (e[i] / fit.position_std[i].unwrap()).powi(2);
            }
        }
        let z_rms = (z2 / (3 * seeds) as f64).sqrt();
        assert!((0.7..1.3).contains(&z_rms), "error/std RMS {z_rms}");
    }

    #[test]
    fn joint_fit_estimates_the_background() {
        let g = CrossGradiometer::with_delta_h(0.5, 0.005).unwrap();
        let st = line();
        let b0 = Vec3::new(2e-5, -3e-6, 4.5e-5);
        let model = FieldModel {
            dipoles: vec![source()],
            background: b0,
        };
        let r = simulate(
            &g,
            &model,
            &st,
            Some(Noise {
                sigma: 1e-12,
                seed: 3,
            }),
        )
        .unwrap();
        // Start the background at zero, as a user who does not know it would.
        let fit = fit_joint(
            &g,
            &st,
            &r,
            BackgroundMode::Estimate {
                initial: Vec3::zeros(),
            },
            None,
            None,
        );
        let fit = fit.unwrap();
        assert!(fit.converged);
        assert!(
            (fit.source.position - source().position).norm() < 1e-2,
            "{:?}",
            fit.source.position
        );
        assert!(
            (fit.background - b0).norm() < 1e-12,
            "{:?}",
            fit.background - b0
        );
        assert!(
            fit.background_std
                .unwrap()
                .iter()
                .all(|s| s.unwrap() < 1e-12)
        );
    }

    #[test]
    fn euler_with_background_finds_source_and_background() {
        let g = CrossGradiometer::nominal(0.5).unwrap();
        let b0 = Vec3::new(2e-5, -3e-6, 4.5e-5);
        let model = FieldModel {
            dipoles: vec![source()],
            background: b0,
        };
        let st = line();
        let r = simulate(&g, &model, &st, None).unwrap();
        let (s, b) = euler_background_start(&g, &st, &r).unwrap().unwrap();
        assert!(
            (s.position - source().position).norm() < 0.05,
            "{:?}",
            s.position
        );
        assert!((b - b0).norm() < 1e-3 * b0.norm(), "{:?}", b - b0);
        assert!((s.moment - source().moment).norm() < 1e-2 * source().moment.norm());
        // Plain Euler with the background left in is nowhere near.
        let plain = median_euler_start(&g, &st, &r, &Vec3::zeros())
            .unwrap()
            .unwrap();
        assert!((plain.position - source().position).norm() > 10.0);
    }

    #[test]
    fn per_sample_standard_errors_are_honest() {
        let g = CrossGradiometer::nominal(0.5).unwrap();
        let model = FieldModel::single(source());
        let pose = Pose::new(Vec3::new(20.0, 20.0, 100.0), 0.0);
        let corr = FirstOrderCorrection::new(&g).unwrap();
        let clean = g.readings(&model, &pose).unwrap();
        let mut z2 = 0.0;
        let n = 60;
        for seed in 0..n {
            let mut r = [clean];
            crate::physics::survey::add_noise(&mut r, Noise { sigma: 1e-12, seed }).unwrap();
            // σ given: with 12 readings and 6 parameters an estimated σ is itself too noisy.
            let (_, fit) =
                localize_nonlinear(&g, &corr, &pose, &r[0], &Vec3::zeros(), Some(1e-12)).unwrap();
            let e = fit.source.position - source().position;
            for i in 0..3 {
                z2 += (e[i] / fit.position_std[i].unwrap()).powi(2);
            }
        }
        let z_rms = (z2 / (3 * n) as f64).sqrt();
        assert!((0.8..1.2).contains(&z_rms), "error/std RMS {z_rms}");
    }

    #[test]
    fn jacobian_matches_finite_differences_with_background_and_delta_h() {
        let g = CrossGradiometer::with_delta_h(0.5, 0.002)
            .unwrap()
            .with_response(Some(real_response()));
        let poses = [
            Pose::new(Vec3::new(20.0, 20.0, 100.0), 30.0),
            Pose::with_attitude(Vec3::new(-50.0, 20.0, 100.0), [12.0, -7.0, 0.0]),
        ];
        let r = [[Vec3::zeros(); 4]; 2];
        let p = SourceProblem::new(&g, &poses, &r, Vec3::new(1e-5, 0.0, 4e-5), true, true);
        let x = DVector::from_vec(vec![
            0.3, -0.2, 0.5, 4.4e7, 2e5, 9e5, 0.004, 1e-5, 2e-6, 4e-5,
        ]);
        let n = p.n_params();
        let mut jac = DMatrix::zeros(p.n_residuals(), n);
        p.jacobian(&x, &mut jac);
        for j in 0..n {
            let step = [1e-3, 1e-3, 1e-3, 1e2, 1e2, 1e2, 1e-5, 1e-9, 1e-9, 1e-9][j];
            let (mut xp, mut xm) = (x.clone(), x.clone());
            xp[j] += step;
            xm[j] -= step;
            let (mut rp, mut rm) = (
                DVector::zeros(p.n_residuals()),
                DVector::zeros(p.n_residuals()),
            );
            p.residuals(&xp, &mut rp);
            p.residuals(&xm, &mut rm);
            let fd = (rp - rm) / (2.0 * step);
            assert!(
                (fd - jac.column(j)).norm() <= 1e-6 * jac.column(j).norm(),
                "column {j}"
            );
        }
    }

    /// A fit that ends where it has settled ([`FIT_SOURCES_SETTLE`]: one Gauss–Newton step, its
    /// standard errors from the normal equations the step was made from) against the same problem solved to the
    /// relative tests alone, with its standard errors made afresh at the end: over 20 noise
    /// draws of two sources with the Earth's field drifting and every noise, every parameter
    /// within a hundredth of its standard error and every standard error within 0.1 %.
    #[test]
    fn a_settled_fit_is_the_converged_fit() {
        use crate::physics::noise::{NoiseModel, covariance_from_readings, draw_survey_readings};
        use rand::SeedableRng;
        let g = CrossGradiometer::nominal(0.5).unwrap();
        let truth = [
            Dipole::new(Vec3::new(-6.0, -1.0, -5.0), Vec3::new(20.0, -10.0, 30.0)),
            Dipole::new(Vec3::new(8.0, 2.0, -7.0), Vec3::new(-25.0, 30.0, 40.0)),
        ];
        let b0 = Vec3::new(2.1e-5, 1.5e-6, -4.4e-5);
        let rate = Vec3::new(1e-11, -2e-11, 5e-12);
        let poses: Vec<Pose> = (0..4)
            .flat_map(|l| {
                let y = -6.0 + 4.0 * l as f64;
                line_stations(Vec3::new(-30.0, y, 0.0), Vec3::new(30.0, y, 0.0), 61, 0.0).unwrap()
            })
            .collect();
        let times: Vec<f64> = (0..poses.len()).map(|i| i as f64 - 122.0).collect();
        let noise = NoiseModel {
            sigma: 0.05e-9,
            sigma_common: 0.1e-9,
            attitude_sigma: 0.005f64.to_radians(),
        };
        let starts: Vec<Dipole> = truth
            .iter()
            .map(|d| Dipole::new(d.position + Vec3::new(0.8, -0.6, 0.4), d.moment * 1.1))
            .collect();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(43);
        for draw in 0..20 {
            let (reported, readings): (Vec<Pose>, Vec<Readings>) = poses
                .iter()
                .zip(&times)
                .map(|(p, t)| {
                    let model = FieldModel {
                        dipoles: truth.to_vec(),
                        background: b0 + rate * *t,
                    };
                    draw_survey_readings(&g, &model, p, &noise, &mut rng)
                })
                .unzip();
            let cov: Vec<SampleCovariance> = readings
                .iter()
                .map(|r| covariance_from_readings(&g, r, &noise).unwrap())
                .collect();
            let (settled, sources) = fit_sources(
                &g,
                &reported,
                &readings,
                &times,
                &starts,
                b0,
                Some(Vec3::zeros()),
                Weights::Noise(&cov),
            )
            .unwrap();
            assert!(settled.converged, "draw {draw}");
            let mut problem = SourceProblem::new(&g, &reported, &readings, b0, false, true)
                .with_sources(2)
                .with_drift(&times, Vec3::zeros());
            problem.normal_equations = true;
            let x0 = problem.start_vector_of(&starts, 0.0);
            let (full, out) = solve_weighted_outcome(problem, x0, Weights::Noise(&cov)).unwrap();
            assert!(full.converged, "draw {draw}");
            assert!(full.iterations >= settled.iterations);
            for (s, src) in sources.iter().enumerate() {
                let x: Vec<f64> = src
                    .source
                    .position
                    .iter()
                    .chain(src.source.moment.iter())
                    .copied()
                    .collect();
                let std: Vec<f64> = src
                    .position_std
                    .iter()
                    .chain(src.moment_std.iter())
                    .map(|s| s.unwrap())
                    .collect();
                for k in 0..6 {
                    let reference = out.x[6 * s + k];
                    let reference_std = out.std[6 * s + k].unwrap();
                    assert!(
                        (x[k] - reference).abs() <= 0.01 * reference_std,
                        "draw {draw}, source {s}, parameter {k}: {} against {reference} ± {reference_std}",
                        x[k]
                    );
                    assert!(
                        (std[k] / reference_std - 1.0).abs() <= 1e-3,
                        "draw {draw}, source {s}, parameter {k}: σ {} against {reference_std}",
                        std[k]
                    );
                }
            }
        }
    }

    /// Five lines over two sources of different depths and moments, the Earth's field
    /// drifting in the readings: started a few metres and 10 % off, the two-source fit is
    /// exact noise-free; with white, common-mode and attitude noise drawn (each sample's Σ
    /// from its readings) its errors over the standard errors it reports have an RMS within
    /// 0.8–1.25 on every axis of both sources over 200 draws, and χ²/ν averages to 1 within 5 %.
    #[test]
    fn two_sources_with_the_background_fitted_together_are_exact_and_honest() {
        use crate::physics::noise::{NoiseModel, covariance_from_readings, draw_survey_readings};
        use rand::SeedableRng;
        let g = CrossGradiometer::nominal(0.5).unwrap();
        let truth = [
            Dipole::new(Vec3::new(-10.0, -2.0, -8.0), Vec3::new(30.0, -20.0, 60.0)),
            Dipole::new(Vec3::new(12.0, 3.0, -12.0), Vec3::new(-40.0, 50.0, 80.0)),
        ];
        let b0 = Vec3::new(2.1e-5, 1.5e-6, -4.4e-5);
        let rate = Vec3::new(1e-11, -2e-11, 5e-12);
        let poses: Vec<Pose> = (0..5)
            .flat_map(|l| {
                let y = -8.0 + 4.0 * l as f64;
                line_stations(Vec3::new(-40.0, y, 0.0), Vec3::new(40.0, y, 0.0), 41, 0.0).unwrap()
            })
            .collect();
        let times: Vec<f64> = (0..poses.len()).map(|i| i as f64 - 102.0).collect();
        let model_at = |t: f64| FieldModel {
            dipoles: truth.to_vec(),
            background: b0 + rate * t,
        };
        let starts = [
            Dipole::new(
                truth[0].position + Vec3::new(1.0, -1.0, 0.5),
                truth[0].moment * 1.1,
            ),
            Dipole::new(
                truth[1].position + Vec3::new(-1.5, 0.5, -1.0),
                truth[1].moment * 0.9,
            ),
        ];
        let fit = |poses: &[Pose], readings: &[Readings], weights: Weights<'_>| {
            fit_sources(
                &g,
                poses,
                readings,
                &times,
                &starts,
                b0 + Vec3::new(1e-7, -1e-7, 1e-7),
                Some(Vec3::zeros()),
                weights,
            )
            .unwrap()
        };
        let clean: Vec<Readings> = poses
            .iter()
            .zip(&times)
            .map(|(p, t)| g.readings(&model_at(*t), p).unwrap())
            .collect();
        let (shared, sources) = fit(&poses, &clean, Weights::Sigma(Some(1e-11)));
        assert!(shared.converged);
        for (s, d) in sources.iter().zip(&truth) {
            assert!(
                (s.source.position - d.position).norm() < 1e-6,
                "{:?}",
                s.source
            );
            assert!((s.source.moment - d.moment).norm() < 1e-6 * d.moment.norm());
        }
        assert!((shared.background - b0).norm() < 1e-15);
        let noise = NoiseModel {
            sigma: 0.05e-9,
            sigma_common: 0.1e-9,
            attitude_sigma: 0.005f64.to_radians(),
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(17);
        let draws = 200;
        let mut z2 = [[0.0; 3]; 2];
        let mut chi2_over_dof = 0.0;
        for _ in 0..draws {
            let (reported, readings): (Vec<Pose>, Vec<Readings>) = poses
                .iter()
                .zip(&times)
                .map(|(p, t)| draw_survey_readings(&g, &model_at(*t), p, &noise, &mut rng))
                .unzip();
            let cov: Vec<SampleCovariance> = readings
                .iter()
                .map(|r| covariance_from_readings(&g, r, &noise).unwrap())
                .collect();
            let (shared, sources) = fit(&reported, &readings, Weights::Noise(&cov));
            assert!(shared.converged);
            chi2_over_dof += shared.chi2.unwrap() / shared.dof as f64 / draws as f64;
            for ((src, d), z2) in sources.iter().zip(&truth).zip(z2.iter_mut()) {
                for (a, z2) in z2.iter_mut().enumerate() {
                    let z = (src.source.position[a] - d.position[a]) / src.position_std[a].unwrap();
                    *z2 += z * z / draws as f64;
                }
            }
        }
        for (s, axes) in z2.iter().enumerate() {
            for (a, m) in axes.iter().enumerate() {
                let rms = m.sqrt();
                assert!((0.8..1.25).contains(&rms), "source {s} axis {a}: RMS {rms}");
            }
        }
        assert!((chi2_over_dof - 1.0).abs() < 0.05, "χ²/ν {chi2_over_dof}");
    }

    /// A window of 30 tilted samples with the Earth's field drifting, a real response and a
    /// known offset, under the full noise model (white, common-mode, attitude): the fit from a
    /// start metres off finds the source, B0 and Ḃ0 exactly on noise-free readings, and its
    /// reported covariance is the Cramér–Rao bound F⁻¹, F = Σ JᵢᵀΣᵢ⁻¹Jᵢ with Jᵢ the central
    /// differences of the simulated readings in the twelve parameters.
    #[test]
    fn window_fit_is_exact_noise_free_and_reports_the_cramer_rao_bound() {
        use crate::physics::noise::{NoiseModel, attitude_jacobian_at};
        let g = CrossGradiometer::with_delta_h(0.5, 0.002)
            .unwrap()
            .with_response(Some(real_response()));
        let poses: Vec<Pose> = (0..30)
            .map(|i| {
                let x = -150.0 + 10.0 * i as f64;
                let a = i as f64;
                Pose::with_attitude(
                    Vec3::new(x, 20.0 + 0.1 * a, 100.0),
                    [2.0 * (0.3 * a).sin(), -1.5 * (0.2 * a).cos(), 5.0 + 0.5 * a],
                )
            })
            .collect();
        let times: Vec<f64> = (0..30).map(|i| 2.0 * i as f64).collect();
        let reference = times[10];
        let dt: Vec<f64> = times.iter().map(|t| t - reference).collect();
        // θ = position m, moment A·m², B0 T, Ḃ0 T/s.
        let truth = [
            3.0, -4.0, 1.0, 4.5e7, 1e5, 1e6, 21e-6, 1.5e-6, -44e-6, 0.5e-9, -0.2e-9, 0.3e-9,
        ];
        let readings_at = |th: &[f64; 12], i: usize| {
            let v = |k: usize| Vec3::new(th[k], th[k + 1], th[k + 2]);
            let model = FieldModel {
                dipoles: vec![Dipole::new(v(0), v(3))],
                background: v(6) + v(9) * dt[i],
            };
            (g.readings(&model, &poses[i]).unwrap(), model)
        };
        let readings: Vec<Readings> = (0..30).map(|i| readings_at(&truth, i).0).collect();
        let noise = NoiseModel {
            sigma: 0.02e-9,
            sigma_common: 0.05e-9,
            attitude_sigma: 0.005f64.to_radians(),
        };
        let cov: Vec<SampleCovariance> = (0..30)
            .map(|i| {
                let (_, model) = readings_at(&truth, i);
                let j = attitude_jacobian_at(&g, &model, &poses[i]).unwrap();
                SampleCovariance::new(&noise, &j).unwrap()
            })
            .collect();
        let start = Dipole::new(Vec3::new(6.0, -6.0, 5.0), Vec3::new(5e7, 0.0, 0.0));
        let fit = fit_window(
            &g,
            &poses,
            &readings,
            &dt,
            &start,
            Vec3::new(21.005e-6, 1.5e-6, -44e-6),
            Some(Vec3::zeros()),
            Weights::Noise(&cov),
        )
        .unwrap();
        assert!(fit.converged);
        let want = |k: usize| Vec3::new(truth[k], truth[k + 1], truth[k + 2]);
        assert!((fit.source.position - want(0)).norm() < 1e-6);
        assert!((fit.source.moment - want(3)).norm() < 1e-2);
        assert!((fit.background - want(6)).norm() < 1e-15);
        assert!((fit.drift.unwrap() - want(9)).norm() < 1e-17);
        assert!(fit.chi2.unwrap() < 1e-6);
        assert_eq!(fit.dof, 12 * 30 - 12);
        // The bound, from central differences of the simulator.
        let steps = [
            1e-3, 1e-3, 1e-3, 1e2, 1e2, 1e2, 1e-10, 1e-10, 1e-10, 1e-12, 1e-12, 1e-12,
        ];
        let mut fisher = nalgebra::SMatrix::<f64, 12, 12>::zeros();
        for (i, sample_cov) in cov.iter().enumerate() {
            let mut jac = nalgebra::SMatrix::<f64, 12, 12>::zeros();
            for (p, step) in steps.iter().enumerate() {
                let (mut up, mut down) = (truth, truth);
                up[p] += step;
                down[p] -= step;
                let (ru, rd) = (readings_at(&up, i).0, readings_at(&down, i).0);
                for k in 0..4 {
                    for a in 0..3 {
                        jac[(3 * k + a, p)] = (ru[k][a] - rd[k][a]) / (2.0 * step);
                    }
                }
            }
            let sigma_inv = sample_cov.dense().try_inverse().unwrap();
            fisher += jac.transpose() * sigma_inv * jac;
        }
        // Inverted in scaled units (the parameters span 16 decades).
        let d = nalgebra::SVector::<f64, 12>::from_fn(|i, _| fisher[(i, i)].sqrt());
        let scaled = fisher.component_div(&(d * d.transpose()));
        let crb = scaled
            .try_inverse()
            .unwrap()
            .component_div(&(d * d.transpose()));
        let reported = fit.position_covariance.unwrap();
        let bound = crb.fixed_view::<3, 3>(0, 0).into_owned();
        assert!(
            (reported - bound).norm() <= 0.01 * bound.norm(),
            "{reported} vs {bound}"
        );
        let stds = [
            fit.moment_std,
            fit.background_std.unwrap(),
            fit.drift_std.unwrap(),
        ];
        for (b, block) in stds.iter().enumerate() {
            for (a, s) in block.iter().enumerate() {
                let i = 3 * (b + 1) + a;
                let s = s.unwrap();
                let want = crb[(i, i)].sqrt();
                assert!(
                    (s / want - 1.0).abs() < 0.01,
                    "parameter {i}: {s} vs {want}"
                );
            }
        }
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(48))]
        /// The window fit on the normal equations ends where the MINPACK path ends: random
        /// sources, backgrounds, drifts and noise over a 30-sample window, white or with the
        /// attitude term; the same minimum (χ² to 10⁻⁹ relative), the position within 10⁻³ of
        /// its standard error, the standard errors to 10⁻⁶.
        #[test]
        fn the_normal_equations_find_the_minpack_minimum(
            x in -40.0..40.0f64, y in -20.0..20.0f64, depth in 40.0..120.0f64,
            mx in -5e7..5e7f64, my in -5e7..5e7f64, mz in 1e6..5e7f64,
            bx in -3e4..3e4f64, drift in -1.0..1.0f64, seed in 0u64..1000, attitude in proptest::bool::ANY,
        ) {
            use crate::physics::noise::{NoiseModel, attitude_jacobian_at};
            let g = CrossGradiometer::nominal(0.5).unwrap();
            let poses = line_stations(
                Vec3::new(-150.0, 20.0, 0.0),
                Vec3::new(150.0, 20.0, 0.0),
                30,
                0.0,
            )
            .unwrap();
            let source = Dipole::new(Vec3::new(x, y, -depth), Vec3::new(mx, my, mz));
            let b0 = Vec3::new(bx, 1.5e3, -4.4e4) * 1e-9;
            let rate = Vec3::new(drift, -drift, 0.5 * drift) * 1e-9;
            let dt: Vec<f64> = (0..30).map(|i| i as f64 - 15.0).collect();
            let mut readings = simulate(
                &g,
                &FieldModel { dipoles: vec![source], background: b0 },
                &poses,
                Some(Noise { sigma: 2e-11, seed }),
            )
            .unwrap();
            for (r, t) in readings.iter_mut().zip(&dt) {
                for v in r.iter_mut() {
                    *v += rate * *t;
                }
            }
            let noise = NoiseModel {
                sigma: 2e-11,
                sigma_common: 0.0,
                attitude_sigma: if attitude { 0.005f64.to_radians() } else { 0.0 },
            };
            let cov: Vec<SampleCovariance> = poses
                .iter()
                .map(|p| {
                    let model = FieldModel { dipoles: vec![source], background: b0 };
                    let j = attitude_jacobian_at(&g, &model, p).unwrap();
                    SampleCovariance::new(&noise, &j).unwrap()
                })
                .collect();
            let factors = inverse_factors(&cov).unwrap();
            // A start a few metres and per cent off, as euler_window's would be.
            let start = Dipole::new(
                source.position + Vec3::new(2.0, -1.0, 3.0),
                source.moment * 1.05,
            );
            let fit = |normal: bool| {
                let mut p = SourceProblem::new(&g, &poses, &readings, b0, false, true)
                    .with_drift(&dt, Vec3::zeros());
                p.normal_equations = normal;
                let x0 = p.start_vector(&start, 0.0);
                solve_weighted(p, x0, Weights::Whitened { factors: &factors, sigma: 2e-11 })
                    .unwrap()
            };
            let (fast, plain) = (fit(true), fit(false));
            proptest::prop_assert!(fast.converged && plain.converged);
            let (cf, cp) = (fast.chi2.unwrap(), plain.chi2.unwrap());
            proptest::prop_assert!((cf - cp).abs() <= 1e-9 * cp, "chi2 {} vs {}", cf, cp);
            for a in 0..3 {
                let s = plain.position_std[a].unwrap();
                let d = (fast.source.position[a] - plain.source.position[a]).abs();
                proptest::prop_assert!(d <= 1e-3 * s, "axis {}: {} m apart, std {}", a, d, s);
                let sf = fast.position_std[a].unwrap();
                proptest::prop_assert!((sf / s - 1.0).abs() < 1e-6, "std {} vs {}", sf, s);
            }
        }
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]
        /// The normal equations accumulated station by station equal JᵀJ and Jᵀr made from
        /// the whole Jacobian, entry by entry (to 10⁻¹¹ of the diagonal's scale): random
        /// the whole Jacobian, entry by entry (to 10⁻¹¹ of the diagonal's scale): random
        /// known, fitted, or fitted with Ḃ0.
        #[test]
        fn structured_normal_equations_equal_the_jacobians(
            x in -40.0..40.0f64, y in -20.0..20.0f64, depth in 20.0..120.0f64,
            mx in -5e7..5e7f64, my in -5e7..5e7f64, mz in 1e6..5e7f64,
            tilt in -20.0..20.0f64, whiten in proptest::bool::ANY, background in 0usize..3,
            sources in 1usize..4,
        ) {
            use crate::physics::noise::{NoiseModel, attitude_jacobian_at};
            let g = CrossGradiometer::nominal(0.5).unwrap().with_response(Some(real_response()));
            let poses: Vec<Pose> = (0..12)
                .map(|i| {
                    let t = i as f64;
                    Pose::with_attitude(
                        Vec3::new(-60.0 + 10.0 * t, 20.0, 0.0),
                        [tilt * (0.3 * t).sin(), -0.5 * tilt, 7.0 * t],
                    )
                })
                .collect();
            let source = Dipole::new(Vec3::new(x, y, -depth), Vec3::new(mx, my, mz));
            // Further sources along the line, of other moments.
            let all: Vec<Dipole> = (0..sources)
                .map(|s| {
                    let f = s as f64;
                    Dipole::new(
                        source.position + Vec3::new(25.0 * f, -5.0 * f, 3.0 * f),
                        source.moment * (1.0 - 0.3 * f),
                    )
                })
                .collect();
            let b0 = Vec3::new(2.1e-5, 1.5e-6, -4.4e-5);
            let model = FieldModel { dipoles: all.clone(), background: b0 };
            let readings = simulate(&g, &model, &poses, Some(Noise { sigma: 1e-10, seed: 7 }))
                .unwrap();
            let dt: Vec<f64> = (0..12).map(|i| i as f64 - 6.0).collect();
            let noise = NoiseModel {
                sigma: 2e-11,
                sigma_common: 1e-10,
                attitude_sigma: 0.01f64.to_radians(),
            };
            let cov: Vec<SampleCovariance> = poses
                .iter()
                .map(|p| {
                    let j = attitude_jacobian_at(&g, &model, p).unwrap();
                    SampleCovariance::new(&noise, &j).unwrap()
                })
                .collect();
            let factors = inverse_factors(&cov).unwrap();
            let mut problem =
                SourceProblem::new(&g, &poses, &readings, b0 * 0.99, false, background > 0)
                    .with_sources(sources);
            if background == 2 {
                problem = problem.with_drift(&dt, Vec3::new(1e-10, -2e-10, 3e-11));
            }
            if whiten {
                problem.whitened_by(std::borrow::Cow::Borrowed(&factors));
            }
            let starts: Vec<Dipole> = all
                .iter()
                .map(|d| Dipole::new(d.position + Vec3::new(1.0, -2.0, 0.5), d.moment * 0.97))
                .collect();
            let x0 = problem.start_vector_of(&starts, 0.0);
            let mut r = DVector::zeros(problem.n_residuals());
            problem.residuals(&x0, &mut r);
            let n = problem.n_params();
            let (mut a, mut gr) = (DMatrix::zeros(n, n), DVector::zeros(n));
            let (mut a_ref, mut g_ref) = (DMatrix::zeros(n, n), DVector::zeros(n));
            proptest::prop_assert!(problem.normal_equations(&x0, &r, &mut a, &mut gr));
            proptest::prop_assert!(normal_equations_from_jacobian(
                &problem, &x0, &r, &mut a_ref, &mut g_ref
            ));
            for i in 0..n {
                for j in 0..n {
                    let scale = (a_ref[(i, i)] * a_ref[(j, j)]).sqrt();
                    let d = (a[(i, j)] - a_ref[(i, j)]).abs();
                    proptest::prop_assert!(d <= 1e-11 * scale, "A[{},{}]: {} vs {}", i, j, a[(i, j)], a_ref[(i, j)]);
                }
                let scale = (a_ref[(i, i)] * r.norm_squared()).sqrt();
                let d = (gr[i] - g_ref[i]).abs();
                proptest::prop_assert!(d <= 1e-11 * scale, "g[{}]: {} vs {}", i, gr[i], g_ref[i]);
            }
        }
    }

    #[test]
    fn degenerate_inputs_are_errors() {
        let g = CrossGradiometer::nominal(0.5).unwrap();
        let pose = Pose::new(Vec3::new(0.0, 0.0, 100.0), 0.0);
        let corr = FirstOrderCorrection::new(&g).unwrap();
        let zero = [Vec3::zeros(); 4];
        assert!(matches!(
            localize_nonlinear(&g, &corr, &pose, &zero, &Vec3::zeros(), None),
            Err(NonlinearError::Euler(EulerError::Singular { .. }))
        ));
        assert_eq!(
            fit_joint(
                &g,
                &[pose],
                &[zero],
                BackgroundMode::Known(Vec3::zeros()),
                None,
                None
            ),
            Err(PhysicsError::BadStart(
                "Euler fails on every sample (singular tensor)"
            ))
        );
        assert_eq!(
            fit_joint(
                &g,
                &[],
                &[],
                BackgroundMode::Known(Vec3::zeros()),
                None,
                None
            ),
            Err(PhysicsError::NoSamples)
        );
        let mut nan = zero;
        nan[0].x = f64::NAN;
        assert!(fit_sample(&g, &pose, &nan, &Vec3::zeros(), &source(), None).is_err());
        assert_eq!(
            fit_sample(&g, &pose, &zero, &Vec3::zeros(), &source(), Some(-1.0)),
            Err(PhysicsError::InvalidSigma(-1.0))
        );
    }
}
