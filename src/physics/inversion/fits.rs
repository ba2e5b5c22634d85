//! The entry points: one sample, a joint fit over a survey, a window with its drift, many
//! sources together — each with its starting guess (Euler per sample, their median, Euler
//! with a base level).

use super::*;
use crate::physics::dipole::Dipole;
use crate::physics::euler::{
    EulerError, FirstOrderCorrection, OffsetHandling, SourceEstimate, localize_euler,
};
use crate::physics::gradiometer::{CrossGradiometer, Pose, Readings};
use crate::physics::{Mat3, PhysicsError, Vec3, check_finite};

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
        .map(|(c, bw)| crate::physics::euler::moment_from_field(&(c - s), &(bw - b0)))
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
/// errors and the covariances of the position (m²) and of the moment (A²·m⁴), when every
/// parameter is determined.
#[derive(Debug, Clone, PartialEq)]
pub struct SourceFit {
    pub source: Dipole,
    pub position_std: [Option<f64>; 3],
    pub moment_std: [Option<f64>; 3],
    pub position_covariance: Option<Mat3>,
    pub moment_covariance: Option<Mat3>,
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
    fit_sources_navigated(
        gradiometer,
        poses,
        readings,
        times,
        starts,
        background,
        drift,
        weights,
        None,
    )
    .map(|(fit, sources, _)| (fit, sources))
}

/// What [`fit_sources_navigated`] gives: the shared fit, each source's, and each sample's
/// share of χ² when the navigation was marginalised.
pub type NavigatedFit = (NonlinearFit, Vec<SourceFit>, Option<Vec<f64>>);

/// [`fit_sources`] with the platform's navigation errors `nav` marginalised
/// ([`Navigation`]; its process on the survey's clock `nav.1`, s, one time a sample, needed
/// with a correlation time): the sources, background and drift moved by the augmented
/// problem's step, their standard errors and χ² from it; with each sample's share of χ² (its
/// whitened residuals' square and the prior's term shared evenly). Without `nav` (or one with
/// no error) it is [`fit_sources`], and no shares.
#[allow(clippy::too_many_arguments)]
pub fn fit_sources_navigated<'w>(
    gradiometer: &CrossGradiometer,
    poses: &[Pose],
    readings: &[Readings],
    times: &[f64],
    starts: &[Dipole],
    background: Vec3,
    drift: Option<Vec3>,
    weights: impl Into<Weights<'w>>,
    nav: Option<(&Navigation, Option<&[f64]>)>,
) -> Result<NavigatedFit, PhysicsError> {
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
    let scale = match weights {
        Weights::Sigma(Some(s)) => 1.0 / (s * NT_PER_T),
        _ => 1.0,
    };
    let (mut fit, mut out, problem) = solve_weighted_problem(problem, x0, weights)?;
    let mut squares = None;
    if let Some((nav, clock)) = nav.filter(|(n, _)| n.is_some())
        && fit.converged
        && let Some(m) = navigation::marginalize(&problem, &out.x, poses, clock, nav, scale)
    {
        out.x += &m.dx;
        out.std = m
            .covariance
            .diagonal()
            .iter()
            .map(|v| (v.is_finite() && *v >= 0.0).then(|| v.sqrt()))
            .collect();
        out.covariance = Some(m.covariance);
        let (d, _, bg) = problem.unpack(&out.x);
        let (chi2, dof, iterations) = (Some(m.chi2), fit.dof, fit.iterations);
        let (sigma, residual_rms) = (fit.sigma, fit.residual_rms);
        fit = to_fit(&problem, &out, d, bg);
        fit.chi2 = chi2;
        fit.dof = dof;
        fit.iterations = iterations;
        fit.sigma = sigma;
        fit.residual_rms = residual_rms;
        squares = Some(m.squares);
    }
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
                moment_covariance: out
                    .covariance
                    .as_ref()
                    .map(|c| c.fixed_view::<3, 3>(i + 3, i + 3).into()),
            }
        })
        .collect();
    Ok((fit, sources, squares))
}
