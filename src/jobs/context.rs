//! What every job is run with: the limits on its size, its deadline, and what a transport
//! asks of a request before running it.

use std::time::Instant;

use super::JobError;

/// What a transport needs to know of a job request before running it.
pub trait JobRequest {
    /// The job's name: "simulate", "localize" or "calibrate" (in metrics and logs).
    const NAME: &'static str;

    /// The title of every problem with an invalid field of this job's requests, whether the
    /// decoder or the job's own checks found it: "invalid localize request".
    const INVALID: &'static str;

    /// True when the job takes a few microseconds (a handful of samples by Euler, a known-source
    /// calibration): it is then run where the request was decoded instead of on the pool.
    fn is_cheap(&self) -> bool;

    /// The job's size as the request states it: samples, stations (or line points) or
    /// rotations.
    fn size(&self) -> usize;
}

/// Limits on the size of one job, configurable at start-up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Samples of a localize job, stations or line points of a simulate job.
    pub max_samples: usize,
    /// Rotations of a calibrate job.
    pub max_rotations: usize,
    /// Samples of a joint fit (its Jacobian is 12 × samples × 9 numbers).
    pub max_joint_samples: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_samples: 1_000_000,
            max_rotations: 10_000,
            max_joint_samples: 200_000,
        }
    }
}

/// What a job may use: its limits and the instant by which it must be done.
#[derive(Debug, Clone, Copy)]
pub struct JobContext {
    pub limits: Limits,
    pub deadline: Option<Instant>,
}

impl JobContext {
    pub fn new(limits: Limits) -> Self {
        Self {
            limits,
            deadline: None,
        }
    }

    /// Fail with a timeout once the deadline has passed; jobs call this between chunks.
    pub fn check_deadline(&self) -> Result<(), JobError> {
        match self.deadline {
            Some(d) if Instant::now() >= d => Err(JobError::timeout()),
            _ => Ok(()),
        }
    }
}
