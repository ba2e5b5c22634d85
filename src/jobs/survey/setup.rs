//! A localize job's set-up — the gradiometer, the method, the background, σ, validated once
//! (a stream's first message fixes it for every batch) — and what it makes of one sample:
//! Euler with the first-order offset correction (in vector lanes, four samples at a time, with
//! the checked path for a sample the lanes find unfit), then, for the nonlinear method, the
//! Levenberg–Marquardt fit started from Euler's answer.

use super::terms::{
    BackgroundSpec, DEFAULT_MAX_RELATIVE_ERROR, DEFAULT_MIN_P_VALUE, DriftSpec, LagSpec,
    MIN_SIGMA_NT, Method, NoiseModelSpec,
};
use crate::jobs::spec::{arr, finite, rows, v3};
use crate::jobs::{
    Check, Diagnostics, Estimate, GradiometerSpec, JobError, SourceFit, Status, T_PER_NT, V3,
};
use crate::physics::euler::{
    EulerError, FirstOrderCorrection, OffsetHandling, SourceEstimate, euler_at,
};
use crate::physics::inversion::{Navigation, Weights, fit_sample};
use crate::physics::lanes::{
    EulerLanes, EulerOut, Frame, Level, StationLanes, Tilted, WIDTH, run_wide, run_wide_tilted,
};
use crate::physics::noise::{NoiseModel, SampleCovariance, covariance_seen};
use crate::physics::uncertainty::{ReadingImages, euler_covariance, euler_covariance_under};
use crate::physics::window::Drift;
use crate::physics::{
    CrossGradiometer, Dipole, Mat3, Pose, Readings, Vec3, reading_residual_rms_local,
};

/// One sample in one lane of the form `F`.
#[inline(always)]
fn lane_of<F: Frame<1>>(pose: &Pose, readings: &Readings) -> StationLanes<1, F> {
    let mut st = StationLanes::<1, F>::default();
    st.set(0, pose, readings);
    st
}

/// What a job says of its readings, as the request gives it (shorthands and all): the
/// background, the noise model, the threshold of `uncertain`, and whether the job has a joint
/// fit (which may estimate the background).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Terms {
    pub background: Option<BackgroundSpec>,
    pub background_nt: Option<V3>,
    pub estimate_background: bool,
    pub noise: Option<NoiseModelSpec>,
    pub sigma_nt: Option<f64>,
    pub max_relative_error: Option<f64>,
    pub min_p_value: Option<f64>,
    pub joint: bool,
    /// The job marginalises the navigation errors of `noise` (targets); otherwise they are
    /// refused.
    pub navigation: bool,
    /// When the readings were taken against their stamps (the window methods: known only).
    pub lag: Option<LagSpec>,
}

/// The background a set-up works with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Background {
    /// The readings hold the anomaly only.
    None,
    /// Known, T, world: subtracted.
    Known(Vec3),
    /// Fitted by the joint fit (a constant field); the per-sample estimates wait for it.
    Estimate,
}

/// A validated per-sample set-up: what a stream's first message fixes.
#[derive(Debug, Clone)]
pub struct Setup {
    pub gradiometer: CrossGradiometer,
    pub correction: FirstOrderCorrection,
    pub method: Method,
    /// What the background is taken to be.
    pub mode: Background,
    /// How a window method's base level moves over its window.
    pub drift: Drift,
    /// T, world: the known field, or (until the joint fit has found it) zero.
    pub background: Vec3,
    /// The readings' noise (a known background's σ joined to its common-mode term), when
    /// known.
    pub noise: Option<NoiseModel>,
    /// T: the noise model's σ.
    pub sigma: Option<f64>,
    /// An estimate whose predicted 1-σ position error exceeds this fraction of its range is
    /// `uncertain`.
    pub max_relative_error: f64,
    /// A fit whose χ² has a p-value below this is `inconsistent`.
    pub min_p_value: f64,
    /// The platform's navigation errors, which the window fits marginalise.
    pub navigation: Option<Navigation>,
    /// The readings' known lag, s: each sample moved back along its line before the window
    /// fits.
    pub lag: Option<f64>,
    /// The unit readings' images through the correction, when σ is known (Euler's
    /// covariance).
    images: Option<ReadingImages>,
    /// The gradiometer, correction, background (and σ) as Euler's lanes use them.
    lanes: EulerLanes,
}

/// The request's background, its shorthands merged: the spec and the pointer its errors
/// name.
fn merged_background(c: &mut Check, t: &Terms, base: &str) -> Option<(BackgroundSpec, String)> {
    match (t.background, t.background_nt, t.estimate_background) {
        (Some(b), known, estimate) => {
            if known.is_some() {
                c.fail(
                    format!("{base}/background_nt"),
                    "give background or its shorthand background_nt, not both",
                );
            }
            if estimate {
                c.fail(
                    format!("{base}/estimate_background"),
                    "give background or its shorthand estimate_background, not both",
                );
            }
            Some((b, format!("{base}/background")))
        }
        (None, Some(_), true) => {
            c.fail(
                format!("{base}/estimate_background"),
                "background_nt says the background is known, estimate_background that it is \
                 fitted: give one (or background: {\"mode\": \"estimate\"})",
            );
            None
        }
        (None, Some(field_nt), false) => Some((
            BackgroundSpec::Known {
                field_nt,
                sigma_nt: None,
            },
            format!("{base}/background_nt"),
        )),
        (None, None, true) => Some((
            BackgroundSpec::Estimate { drift: None },
            format!("{base}/estimate_background"),
        )),
        (None, None, false) => None,
    }
}

/// A request's noise model, its shorthand `sigma_nt` merged, in SI (T, rad), without a
/// background's σ; pointers under `base`.
/// The known lag of `terms` (s), validated for `method` (pointers under `base`): only the
/// window methods without the joint fit take one, and only as known.
fn lag_of(c: &mut Check, terms: &Terms, method: Method, base: &str) -> Option<f64> {
    let lag = terms.lag?;
    if let Some((field, rule)) = lag.problem() {
        c.fail(format!("{base}/lag{field}"), rule);
        return None;
    }
    match lag {
        LagSpec::None => None,
        LagSpec::Estimate => {
            c.fail(
                format!("{base}/lag"),
                "a window is one line, where a lag moves the source along the track and cannot \
                 be told from its position: estimate it with targets over lines flown both ways \
                 and give it here as {\"mode\": \"known\", \"lag_s\": τ}",
            );
            None
        }
        LagSpec::Known { .. } if !method.is_window() || terms.joint => {
            c.fail(
                format!("{base}/lag"),
                "a lag moves each sample back along its line: the window methods (without the \
                 joint fit) take it",
            );
            None
        }
        LagSpec::Known { lag_s } => Some(lag_s),
    }
}

/// A noise model's navigation errors refused by a job (`who`) that does not model them, at
/// each field given.
pub(crate) fn refuse_navigation(
    c: &mut Check,
    noise: Option<&NoiseModelSpec>,
    base: &str,
    who: &str,
) {
    let Some(n) = noise else { return };
    for (name, given) in [
        ("position_sigma_m", n.position_sigma_m.is_some()),
        ("position_correlation_s", n.position_correlation_s.is_some()),
        ("heading_bias_sigma_deg", n.heading_bias_sigma_deg.is_some()),
    ] {
        if given {
            c.fail(
                format!("{base}/noise/{name}"),
                format!(
                    "{who} do not model the navigation's errors: only targets marginalises them \
                     (leave it out here)"
                ),
            );
        }
    }
}

/// The navigation errors of a noise model (`noise`, under `base`), validated: each σ finite
/// and ≥ 0, the correlation time finite and > 0 and only with `position_sigma_m`; `None`
/// when it names none (or all zero).
pub(crate) fn navigation_of(
    c: &mut Check,
    noise: Option<&NoiseModelSpec>,
    base: &str,
) -> Option<Navigation> {
    let n = noise?;
    let mut ok = true;
    let position = n.position_sigma_m.unwrap_or([0.0; 3]);
    if !position.iter().all(|s| s.is_finite() && *s >= 0.0) {
        c.fail(
            format!("{base}/noise/position_sigma_m"),
            "must be three finite numbers >= 0 (m: east, north, up)",
        );
        ok = false;
    }
    if let Some(tau) = n.position_correlation_s {
        if !(tau.is_finite() && tau > 0.0) {
            c.fail(
                format!("{base}/noise/position_correlation_s"),
                "must be a finite number > 0 (s)",
            );
            ok = false;
        } else if n.position_sigma_m.is_none() {
            c.fail(
                format!("{base}/noise/position_correlation_s"),
                "is the correlation of position_sigma_m's error: give position_sigma_m too",
            );
            ok = false;
        }
    }
    let heading = n.heading_bias_sigma_deg.unwrap_or(0.0);
    if !(heading.is_finite() && heading >= 0.0) {
        c.fail(
            format!("{base}/noise/heading_bias_sigma_deg"),
            "must be a finite number >= 0 (degrees)",
        );
        ok = false;
    }
    let nav = Navigation {
        position_sigma: Vec3::from(position),
        correlation: n.position_correlation_s,
        heading_sigma: heading.to_radians(),
    };
    (ok && nav.is_some()).then_some(nav)
}

pub(crate) fn merged_noise(
    c: &mut Check,
    noise: Option<NoiseModelSpec>,
    sigma_nt: Option<f64>,
    base: &str,
) -> Option<NoiseModel> {
    let (spec, at) = match (noise, sigma_nt) {
        (Some(n), s) => {
            if s.is_some() {
                c.fail(
                    format!("{base}/sigma_nt"),
                    "give noise or its shorthand sigma_nt, not both",
                );
            }
            (n, format!("{base}/noise/sigma_nt"))
        }
        (None, Some(s)) => (NoiseModelSpec::white(s), format!("{base}/sigma_nt")),
        (None, None) => return None,
    };
    let mut ok = true;
    if !(spec.sigma_nt.is_finite() && spec.sigma_nt >= MIN_SIGMA_NT) {
        c.fail(
            at,
            format!("must be a finite number >= {MIN_SIGMA_NT} (nT)"),
        );
        ok = false;
    }
    let mut at_least_zero = |name: &str, x: Option<f64>| {
        let x = x.unwrap_or(0.0);
        if !(x.is_finite() && x >= 0.0) {
            c.fail(
                format!("{base}/noise/{name}"),
                "must be a finite number >= 0",
            );
            ok = false;
        }
        x
    };
    let common = at_least_zero("sigma_common_nt", spec.sigma_common_nt);
    let attitude = at_least_zero("attitude_sigma_deg", spec.attitude_sigma_deg);
    ok.then(|| NoiseModel {
        sigma: spec.sigma_nt * T_PER_NT,
        sigma_common: common * T_PER_NT,
        attitude_sigma: attitude.to_radians(),
    })
}

impl Setup {
    /// Validate the gradiometer, the background, the noise and the uncertain-status threshold;
    /// pointers are under `base`.
    pub fn new(
        gradiometer: &GradiometerSpec,
        method: Method,
        terms: &Terms,
        base: &str,
        title: &str,
    ) -> Result<Self, JobError> {
        let mut c = Check::default();
        let g = c.gradiometer(|| format!("{base}/gradiometer"), gradiometer);
        let mut noise = merged_noise(&mut c, terms.noise, terms.sigma_nt, base);
        // The fits of many samples marginalise the navigation: targets', and the window
        // method's (not with the joint fit, whose one source the whole survey shares).
        let navigation = if terms.navigation || (method == Method::Window && !terms.joint) {
            navigation_of(&mut c, terms.noise.as_ref(), base)
        } else {
            refuse_navigation(
                &mut c,
                terms.noise.as_ref(),
                base,
                "euler, nonlinear, euler_window and the joint fit",
            );
            None
        };
        let lag = lag_of(&mut c, terms, method, base);
        let merged = merged_background(&mut c, terms, base);
        let mut drift = Drift::Constant;
        if method.is_window() {
            match &merged {
                None => drift = Drift::Linear,
                Some((BackgroundSpec::Estimate { drift: d }, _)) => {
                    drift = match d {
                        Some(DriftSpec::Constant) => Drift::Constant,
                        _ => Drift::Linear,
                    }
                }
                Some((_, at)) => c.fail(
                    at.clone(),
                    "the window methods fit the uniform background themselves: give \
                     {\"mode\": \"estimate\"} (the default) or leave background out",
                ),
            }
        }
        let (mode, background) = match merged {
            None if terms.joint || method.is_window() => (Background::Estimate, Vec3::zeros()),
            None => {
                c.fail(
                    format!("{base}/background"),
                    "say what the readings carry besides the anomaly: {\"mode\": \"none\"} \
                     when the background was removed, {\"mode\": \"known\", \"field_nt\": \
                     [x, y, z]} or, with joint, {\"mode\": \"estimate\"}; one sample cannot \
                     tell a uniform background (the Earth's field) from a distant source",
                );
                (Background::None, Vec3::zeros())
            }
            Some((BackgroundSpec::None, _)) => (Background::None, Vec3::zeros()),
            Some((BackgroundSpec::Known { field_nt, sigma_nt }, at)) => {
                let known_at = if at.ends_with("/background") {
                    format!("{at}/field_nt")
                } else {
                    at.clone()
                };
                let field = c.finite3(|| known_at.clone(), &field_nt) * T_PER_NT;
                if let Some(s) = sigma_nt {
                    if s.is_finite() && s >= 0.0 {
                        if let Some(n) = noise.as_mut() {
                            n.sigma_common = n.sigma_common.hypot(s * T_PER_NT);
                        }
                    } else {
                        c.fail(
                            format!("{at}/sigma_nt"),
                            "must be a finite number >= 0 (nT)",
                        );
                    }
                }
                (Background::Known(field), field)
            }
            Some((BackgroundSpec::Estimate { .. }, _)) if method.is_window() => {
                (Background::Estimate, Vec3::zeros())
            }
            Some((BackgroundSpec::Estimate { drift }, at)) => {
                if !terms.joint {
                    c.fail(
                        at.clone(),
                        "the background is estimated by the joint fit (joint = true) or a \
                         window method (euler_window, window); euler and nonlinear take one sample at \
                         a time, which cannot tell it from a distant source",
                    );
                }
                if drift == Some(DriftSpec::Linear) && terms.joint {
                    c.fail(
                        format!("{at}/drift"),
                        "the joint fit fits a constant background: drift must be constant",
                    );
                }
                (Background::Estimate, Vec3::zeros())
            }
        };
        // Known or estimated, a background is turned by the gains' unmeasured rotation into
        // every reading: a known one leaks, and an estimated one cannot absorb the leak, which
        // turns with the heading (≈ 2|B0|θ between opposite headings).
        if gradiometer.unaligned() && mode != Background::None {
            c.fail(
                format!("{base}/gradiometer/gains_frame"),
                "gains in sensor 1's frame (a magnitude-only array calibration) are turned from \
                 the attitudes' frame by a rotation nobody has measured, which leaks part of the \
                 background into every reading (0.1 degree of a 49,000 nT field: 86 nT, its sign \
                 turning with the heading, so that no estimated background absorbs it); align \
                 them first (calibrate with model align), or give readings with the background \
                 removed (background none)",
            );
        }
        if let Some(x) = terms.max_relative_error
            && !(x.is_finite() && x > 0.0)
        {
            c.fail(
                format!("{base}/max_relative_error"),
                "must be a finite number > 0 (a fraction of the range)",
            );
        }
        if let Some(p) = terms.min_p_value
            && !(p > 0.0 && p < 1.0)
        {
            c.fail(
                format!("{base}/min_p_value"),
                "must be a number in (0, 1) (a p-value)",
            );
        }
        c.finish(title)?;
        let gradiometer = g.ok_or_else(|| {
            JobError::field(title, format!("{base}/gradiometer"), "invalid gradiometer")
        })?;
        let correction = FirstOrderCorrection::new(&gradiometer).map_err(|e| {
            JobError::field(
                title,
                format!("{base}/gradiometer/sensor_offsets_m"),
                e.to_string(),
            )
        })?;
        let images = noise.map(|_| ReadingImages::new(&correction, gradiometer.response()));
        let mut setup = Self {
            lanes: EulerLanes::new(&gradiometer, &correction, &background),
            images,
            gradiometer,
            correction,
            method,
            mode,
            drift,
            background,
            sigma: noise.map(|n| n.sigma),
            noise,
            max_relative_error: terms
                .max_relative_error
                .unwrap_or(DEFAULT_MAX_RELATIVE_ERROR),
            min_p_value: terms.min_p_value.unwrap_or(DEFAULT_MIN_P_VALUE),
            navigation,
            lag,
        };
        setup.lanes = setup.make_lanes();
        Ok(setup)
    }

    /// Euler's lanes for this set-up: the background, and the noise model when there is one
    /// (σ alone, or the whole model with its common-mode and attitude terms).
    fn make_lanes(&self) -> EulerLanes {
        let lanes = EulerLanes::new(&self.gradiometer, &self.correction, &self.background);
        match (self.noise, &self.images) {
            (Some(n), Some(images)) if self.full_noise() => lanes.with_noise_model(images, &n),
            (Some(n), Some(images)) => lanes.with_noise(images, n.sigma),
            _ => lanes,
        }
    }

    /// The noise has a term beyond white: Euler's covariance is taken sample by sample.
    pub(super) fn full_noise(&self) -> bool {
        self.noise
            .is_some_and(|n| n.sigma_common > 0.0 || n.attitude_sigma > 0.0)
    }

    /// The same set-up with the background found by the joint fit, `field` (T, world).
    pub fn with_background(&self, field: Vec3) -> Self {
        let mut s = self.clone();
        s.mode = Background::Known(field);
        s.background = field;
        s.lanes = s.make_lanes();
        s
    }

    /// Each sample's Σ when the noise has a term beyond white (the fits then weight by it);
    /// `None` for white noise, or when a sample's Σ cannot be formed.
    pub fn covariances(&self, samples: &[(Pose, Readings)]) -> Option<Vec<SampleCovariance>> {
        if !self.full_noise() {
            return None;
        }
        samples.iter().map(|(_, r)| self.covariance_of(r)).collect()
    }

    /// One sample's Σ from its readings (T, sensor frame).
    pub(super) fn covariance_of(&self, readings: &Readings) -> Option<SampleCovariance> {
        let seen = self.gradiometer.undo_response(readings);
        let (t, _) = self.correction.apply(&seen);
        self.sample_covariance(&seen, &t)
    }

    /// The sample's Σ (T², over the twelve readings) under the noise model: the attitude term
    /// from what the sensors saw (`seen`, the response undone, gradiometer frame) and the
    /// measured tensor `t` (T/m, gradiometer frame).
    fn sample_covariance(&self, seen: &Readings, t: &Mat3) -> Option<SampleCovariance> {
        covariance_seen(&self.gradiometer, seen, t, self.noise.as_ref()?)
    }

    /// Euler (Eq 5–6, first-order correction) and its residual for one sample: centre m and
    /// heading, world; readings T, sensor frame. The lanes' arithmetic on one lane (bit for bit
    /// what a batch of the columns path gives the sample), or, when it finds the sample
    /// unfit, the checked path, which says why.
    fn euler(&self, pose: &Pose, readings: &Readings) -> Result<Estimate, EulerError> {
        let out = self.one_lane(pose, readings);
        if out.ok[0] {
            Ok(self.lane_estimate(&out, 0))
        } else {
            self.euler_checked(pose, readings)
        }
    }

    /// The lanes on one sample, in the level form when it is level.
    #[inline]
    fn one_lane(&self, pose: &Pose, readings: &Readings) -> EulerOut<1> {
        if pose.is_level() {
            self.lanes.run(&lane_of::<Level<1>>(pose, readings))
        } else {
            self.lanes.run(&lane_of::<Tilted<1>>(pose, readings))
        }
    }

    /// [`Setup::euler`] by `euler_at`, every check in its place: a sample the lanes found
    /// unfit (not finite, singular) gets its error, or its estimate when it is fit after all.
    fn euler_checked(&self, pose: &Pose, readings: &Readings) -> Result<Estimate, EulerError> {
        let rot = pose.rotation();
        // What the sensors saw: the covariance and residual are taken of it.
        let seen = self.gradiometer.undo_response(readings);
        let (sol, bg) = euler_at(
            &self.gradiometer,
            pose,
            &rot,
            readings,
            &self.background,
            OffsetHandling::FirstOrder(&self.correction),
        )?;
        // In the gradiometer frame, where Euler's answer is: the source at −r from the centre.
        let local = Dipole::new(-sol.offset, sol.moment);
        let covariance = self
            .sigma
            .zip(self.images.as_ref())
            .and_then(|(sigma, images)| {
                let (t, b) = self.correction.apply(&seen);
                let b = b - bg;
                if self.full_noise() {
                    let noise = self.sample_covariance(&seen, &t)?;
                    euler_covariance_under(images, &t, &b, &sol, &rot, &noise)
                } else {
                    euler_covariance(images, &t, &b, &sol, &rot, sigma)
                }
                .map(|c| (c.position, c.moment.diagonal()))
            });
        Ok(self.located(
            &SourceEstimate::from_euler_rotated(&sol, pose, &rot),
            reading_residual_rms_local(&self.gradiometer, &seen, &local, &bg) * (1.0 / T_PER_NT),
            covariance,
        ))
    }

    /// Euler's answer for one sample as its estimate: the source (world frame), the RMS of its
    /// readings' residual `residual_nt`, nT (not finite when the numbers overflow: left out),
    /// and, when σ is known, the `covariance` of its position (m², world) and the variances of
    /// its moment ((A·m²)², world axes), judged against `max_relative_error`.
    #[inline]
    fn located(
        &self,
        euler: &SourceEstimate,
        residual_nt: f64,
        covariance: Option<(Mat3, Vec3)>,
    ) -> Estimate {
        let mut e = Estimate::located(euler, finite(residual_nt));
        if let Some((position, moment)) = &covariance {
            let position_std = position.diagonal().map(f64::sqrt);
            let moment_std = moment.map(f64::sqrt);
            e.position_std_m = Some(arr(&position_std));
            e.moment_std_am2 = Some(arr(&moment_std));
            e.position_covariance_m2 = Some(rows(position));
            e.diagnostics.sigma_nt = self.sigma.map(|s| s / T_PER_NT);
            let finite = |x: &f64| x.is_finite();
            if !(position.iter().all(finite)
                && position_std.iter().all(finite)
                && moment_std.iter().all(finite))
            {
                // A σ near f64's range overflows the covariance: `failed`, as the checked
                // path says it.
                return e.sanitized();
            }
            self.judge(&mut e);
        }
        e
    }

    /// Lane `l` of the lanes' answer as its estimate.
    #[inline]
    fn lane_estimate<const L: usize>(&self, out: &EulerOut<L>, l: usize) -> Estimate {
        let (position, moment) = out.source(l);
        self.located(
            &SourceEstimate {
                position: position.into(),
                moment: moment.into(),
                range: out.range.0[l],
                condition_number: out.condition_number.0[l],
            },
            out.residual_rms.0[l] * (1.0 / T_PER_NT),
            out.covariance.as_ref().map(|c| c.lane(l)),
        )
    }

    /// One sample's estimate.
    pub fn estimate(&self, pose: &Pose, readings: &Readings) -> Estimate {
        let mut est = match self.euler(pose, readings) {
            Ok(est) => est,
            Err(e) => return euler_failure(e),
        };
        if self.method == Method::Nonlinear {
            self.refine(&mut est, pose, readings);
            self.judge(&mut est);
        }
        est.sanitized()
    }

    /// The optional columns of this set-up's answers.
    pub fn shape(&self) -> crate::jobs::columns::OptionalColumns {
        let nonlinear = self.method.fits_readings();
        let window = self.method.is_window();
        crate::jobs::columns::OptionalColumns {
            nonlinear,
            uncertainty: nonlinear || self.sigma.is_some(),
            window,
            drift: window && self.drift == Drift::Linear,
            consistency: nonlinear && self.sigma.is_some(),
        }
    }

    /// `uncertain` for a located estimate whose predicted error is too large
    /// ([`Estimate::judge`]).
    #[inline]
    pub(super) fn judge(&self, est: &mut Estimate) {
        est.judge(self.max_relative_error);
        est.test_consistency(self.min_p_value);
    }

    /// The estimate of Euler's checked path for one sample, and whether Euler found one of its
    /// numbers not finite.
    fn checked_outcome(&self, pose: &Pose, readings: &Readings) -> (Estimate, bool) {
        match self.euler_checked(pose, readings) {
            Ok(est) => (est.sanitized(), false),
            Err(e) => (euler_failure(e), e == EulerError::NonFinite),
        }
    }

    /// The outcomes of samples `from..to`, in order, each given to `visit(i, outcome)`. Euler
    /// runs [`WIDTH`] samples at a time in vector lanes (the rest one lane each), a sample the
    /// lanes find unfit by the checked path; the nonlinear method sample by sample
    /// ([`Setup::estimate`]). A batch runs in the level form when all its samples are level,
    /// in the tilted form when none is, and otherwise one lane each in its own form, so that
    /// a sample's answer never depends on its neighbours.
    pub(crate) fn outcomes(
        &self,
        from: usize,
        to: usize,
        sample: &impl Fn(usize) -> (Pose, Readings),
        mut visit: impl FnMut(usize, &Estimate, bool),
    ) {
        if self.method == Method::Nonlinear {
            for i in from..to {
                let (p, r) = sample(i);
                visit(i, &self.estimate(&p, &r), false);
            }
            return;
        }
        let whole = from + (to - from) / WIDTH * WIDTH;
        if whole > from {
            // Made only for a batch: a kilobyte to set up is much of a one-sample job.
            let mut st = StationLanes::<WIDTH, Level<WIDTH>>::default();
            let mut tilted = StationLanes::<WIDTH, Tilted<WIDTH>>::default();
            let mut kept = [(Pose::new(Vec3::zeros(), 0.0), [Vec3::zeros(); 4]); WIDTH];
            for first in (from..whole).step_by(WIDTH) {
                for (l, k) in kept.iter_mut().enumerate() {
                    *k = sample(first + l);
                }
                let level = kept.iter().filter(|k| k.0.is_level()).count();
                let out = if level == WIDTH {
                    for (l, k) in kept.iter().enumerate() {
                        st.set(l, &k.0, &k.1);
                    }
                    run_wide(&self.lanes, &st)
                } else if level == 0 {
                    for (l, k) in kept.iter().enumerate() {
                        tilted.set(l, &k.0, &k.1);
                    }
                    run_wide_tilted(&self.lanes, &tilted)
                } else {
                    for (l, (p, r)) in kept.iter().enumerate() {
                        let out = self.one_lane(p, r);
                        let (e, non_finite) = self.lane_outcome(&out, 0, p, r);
                        visit(first + l, &e, non_finite);
                    }
                    continue;
                };
                for (l, (p, r)) in kept.iter().enumerate() {
                    let (e, non_finite) = self.lane_outcome(&out, l, p, r);
                    visit(first + l, &e, non_finite);
                }
            }
        }
        // The rest one lane each (a small job is one sample: no padding to a batch).
        for i in whole..to {
            let (p, r) = sample(i);
            let out = self.one_lane(&p, &r);
            let (e, non_finite) = self.lane_outcome(&out, 0, &p, &r);
            visit(i, &e, non_finite);
        }
    }

    /// Lane `l` of `out` (station `pose`, `readings`) as an outcome.
    #[inline(always)]
    fn lane_outcome<const L: usize>(
        &self,
        out: &EulerOut<L>,
        l: usize,
        pose: &Pose,
        readings: &Readings,
    ) -> (Estimate, bool) {
        if out.ok[l] {
            (self.lane_estimate(out, l), false)
        } else {
            self.checked_outcome(pose, readings)
        }
    }

    /// The nonlinear fit started from Euler's answer `est`, in place of it.
    fn refine(&self, est: &mut Estimate, pose: &Pose, readings: &Readings) {
        let (Some(position), Some(moment)) = (est.source_position_m, est.moment_am2) else {
            return;
        };
        let start = Dipole::new(v3(&position), v3(&moment));
        let noise = if self.full_noise() {
            self.covariance_of(readings)
        } else {
            None
        };
        let weights = match &noise {
            Some(n) => Weights::Noise(std::slice::from_ref(n)),
            None => Weights::Sigma(self.sigma),
        };
        match fit_sample(
            &self.gradiometer,
            pose,
            readings,
            &self.background,
            &start,
            weights,
        ) {
            Ok(fit)
                if fit
                    .source
                    .position
                    .iter()
                    .chain(fit.source.moment.iter())
                    .all(|v| v.is_finite()) =>
            {
                let source = SourceFit::fitted(
                    &fit.source,
                    &fit.position_std,
                    &fit.moment_std,
                    fit.position_covariance.as_ref(),
                );
                est.set_source(source, &pose.centre);
                est.diagnostics.sigma_nt = fit.sigma.and_then(|s| finite(s / T_PER_NT));
                est.diagnostics.sigma_dof =
                    fit.sigma_dof.map(|d| u32::try_from(d).unwrap_or(u32::MAX));
                est.diagnostics.residual_rms_nt = finite(fit.residual_rms / T_PER_NT);
                est.diagnostics.iterations =
                    Some(u32::try_from(fit.iterations).unwrap_or(u32::MAX));
                est.diagnostics.converged = Some(fit.converged);
                est.diagnostics.set_chi2(fit.chi2, fit.dof);
                if !fit.converged {
                    est.status = Status::Failed;
                    est.diagnostics.message = Some("the nonlinear fit did not converge".into());
                }
            }
            Ok(_) => {
                est.status = Status::Failed;
                est.diagnostics.converged = Some(false);
                est.diagnostics.message =
                    Some("the nonlinear fit diverged; the Euler estimate is shown".into());
            }
            Err(e) => {
                est.status = Status::Failed;
                est.diagnostics.message = Some(e.to_string());
            }
        }
    }
}

/// The estimate of a sample Euler could not invert.
fn euler_failure(e: EulerError) -> Estimate {
    let condition = match e {
        EulerError::Singular { condition_number } => Some(condition_number),
        EulerError::NonFinite => None,
    };
    unlocated(condition, e.to_string())
}

/// A sample with no source: `singular` with the tensor's (or the window's) condition number
/// when there is one, `failed` otherwise, and why.
pub(super) fn unlocated(condition_number: Option<f64>, message: String) -> Estimate {
    let status = if condition_number.is_some() {
        Status::Singular
    } else {
        Status::Failed
    };
    Estimate::without_source(
        status,
        Diagnostics {
            tensor_condition_number: condition_number.and_then(finite),
            message: Some(message),
            ..Diagnostics::default()
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::jobs::SampleSpec;
    use crate::jobs::check::sample_si;
    use crate::jobs::localize::LocalizeRequest;
    use crate::physics::reading_residual_rms;

    /// A σ near f64's range overflows Euler's covariance: the estimate is `failed` with no
    /// numbers (never a NaN standard error, which JSON would write as null), on the lanes and
    /// on the checked path alike.
    #[test]
    fn a_covariance_that_overflows_fails_the_estimate() {
        let base: LocalizeRequest =
            serde_json::from_str(include_str!("../../../examples/localize.json")).unwrap();
        let (p, r) = sample_si(&base.samples[0]);
        for full in [false, true] {
            let terms = Terms {
                background: Some(BackgroundSpec::None),
                noise: Some(NoiseModelSpec {
                    attitude_sigma_deg: full.then_some(0.01),
                    ..NoiseModelSpec::white(7e149)
                }),
                ..Terms::default()
            };
            let setup = Setup::new(&base.gradiometer, Method::Euler, &terms, "", "t").unwrap();
            // Through the floor's estimates: five samples, four of them in one batch of lanes.
            let batch = super::super::Batch::rows(vec![base.samples[0]; 5], "/samples", 0, "t");
            let ctx = crate::jobs::JobContext::new(crate::jobs::Limits::default());
            let rows = super::super::estimates(&setup, &batch, &None, &ctx).unwrap();
            let one = setup.estimate(&p, &r);
            for e in rows.iter().chain([&one]) {
                assert_eq!(e.status, Status::Failed, "{full}: {e:?}");
                assert!(e.moment_std_am2.is_none() && e.position_std_m.is_none());
            }
        }
    }

    /// The residual taken in the gradiometer frame from Euler's own answer is the one of the
    /// world-frame estimate, rotated back (`reading_residual_rms`), to rounding.
    #[test]
    fn the_residual_in_the_gradiometer_frame_is_the_world_frames() {
        let base: LocalizeRequest =
            serde_json::from_str(include_str!("../../../examples/localize.json")).unwrap();
        let r0 = base.samples[0];
        let terms = Terms {
            background_nt: Some([30.0, -20.0, 45.0]),
            ..Terms::default()
        };
        let setup = Setup::new(&base.gradiometer, Method::Euler, &terms, "", "t").unwrap();
        for i in 0..50 {
            let spec = SampleSpec {
                position_m: [i as f64 - 25.0, 20.0, 100.0],
                heading_deg: Some(37.0 * i as f64),
                attitude_deg: None,
                readings_nt: r0
                    .readings_nt
                    .map(|r| r.map(|x| x * (1.0 + 0.02 * i as f64))),
                line: None,
                time_s: None,
            };
            let (p, r) = sample_si(&spec);
            let est = setup.euler(&p, &r).unwrap();
            let source = est.source().expect("located");
            let world = reading_residual_rms(
                &setup.gradiometer,
                &p,
                &p.rotation(),
                &r,
                &Dipole::new(v3(&source.source_position_m), v3(&source.moment_am2)),
                &setup.background,
            ) / T_PER_NT;
            let residual = est.diagnostics.residual_rms_nt.expect("finite");
            assert!(residual > 0.0);
            assert!(
                (residual - world).abs() <= 1e-9 * world.max(1e-3),
                "{i}: {residual} vs {world}"
            );
        }
    }
}
