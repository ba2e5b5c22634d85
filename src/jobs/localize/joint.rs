//! The joint fit: one source (and, when asked, the uniform background) fitted to every sample
//! of a job at the sensors' real positions.

use super::TITLE;
use super::request::JointFit;
use crate::jobs::spec::{finite, std3};
use crate::jobs::survey::{Background, Setup};
use crate::jobs::{Diagnostics, Estimate, JobError, SourceFit, Status, T_PER_NT};
use crate::physics::inversion::Weights;
use crate::physics::{BackgroundMode, PhysicsError, Pose, Readings, Vec3, fit_joint};

/// Fit one dipole to `samples` (centre m and heading, world; readings T), with `setup`'s
/// gradiometer, background (T, world; fitted too when its mode is `estimate`) and noise
/// model; the answer in the contract's units (m, A·m², nT, world).
pub(super) fn joint_fit(setup: &Setup, samples: &[(Pose, Readings)]) -> Result<JointFit, JobError> {
    let (poses, readings): (Vec<Pose>, Vec<Readings>) = samples.iter().copied().unzip();
    let mode = if setup.mode == Background::Estimate {
        BackgroundMode::Estimate {
            initial: setup.background,
        }
    } else {
        BackgroundMode::Known(setup.background)
    };
    let noise = setup.covariances(samples);
    let weights = match &noise {
        Some(n) => Weights::Noise(n),
        None => Weights::Sigma(setup.sigma),
    };
    let fit = fit_joint(&setup.gradiometer, &poses, &readings, mode, None, weights).map_err(
        |e| match e {
            PhysicsError::BadStart(why) => JobError::field(
                TITLE,
                "/samples",
                format!("the joint fit cannot start: {why}"),
            ),
            other => JobError::field(TITLE, "/samples", other.to_string()),
        },
    )?;
    let source = SourceFit::fitted(
        &fit.source,
        &fit.position_std,
        &fit.moment_std,
        fit.position_covariance.as_ref(),
    )
    .finite_covariance();
    if !source.is_finite() || !fit.background.iter().all(|x| x.is_finite()) {
        return Err(JobError::field(
            TITLE,
            "/samples",
            "the joint fit diverged: the samples do not determine one dipole",
        ));
    }
    let nt = |v: &Vec3| [v.x / T_PER_NT, v.y / T_PER_NT, v.z / T_PER_NT];
    // The status as an estimate's: failed when not converged, inconsistent when χ² says so.
    let mut judged = Estimate::without_source(
        if fit.converged {
            Status::Ok
        } else {
            Status::Failed
        },
        Diagnostics::default(),
    );
    judged.diagnostics.set_chi2(fit.chi2, fit.dof);
    if !fit.converged {
        judged.diagnostics.message = Some("the joint fit did not converge".into());
    }
    judged.test_consistency(setup.min_p_value);
    let d = judged.diagnostics;
    Ok(JointFit {
        status: judged.status,
        fit: d.fit,
        message: d.message,
        source,
        background_nt: nt(&fit.background),
        background_std_nt: fit
            .background_std
            .as_ref()
            .and_then(std3)
            .map(|s| [s[0] / T_PER_NT, s[1] / T_PER_NT, s[2] / T_PER_NT]),
        // A fit that diverged has no residual: NaN here, null in JSON.
        residual_rms_nt: finite(fit.residual_rms / T_PER_NT).unwrap_or(f64::NAN),
        iterations: u32::try_from(fit.iterations).unwrap_or(u32::MAX),
        converged: fit.converged,
        sigma_nt: fit.sigma.and_then(|s| finite(s / T_PER_NT)),
        sigma_dof: fit.sigma_dof.map(|d| u32::try_from(d).unwrap_or(u32::MAX)),
    })
}
