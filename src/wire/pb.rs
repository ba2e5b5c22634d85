//! The protobuf types generated from `proto/magtensor/v1/magtensor.proto` (by `build.rs`), the
//! encoded descriptor set that gRPC reflection serves, and the enums' mapping to the jobs'.
#![allow(clippy::all, clippy::pedantic, missing_docs)]

tonic::include_proto!("magtensor.v1");

/// The encoded `FileDescriptorSet` of `magtensor.v1`, for reflection.
pub const FILE_DESCRIPTOR_SET: &[u8] = tonic::include_file_descriptor_set!("magtensor_descriptor");

use crate::jobs::calibrate::Model;
use crate::jobs::survey::Method as JobMethod;
use crate::jobs::{GainsFrame as JobGainsFrame, Status};

impl From<Status> for EstimateStatus {
    fn from(s: Status) -> Self {
        match s {
            Status::Ok => EstimateStatus::Ok,
            Status::Uncertain => EstimateStatus::Uncertain,
            Status::Singular => EstimateStatus::Singular,
            Status::Failed => EstimateStatus::Failed,
            Status::Inconsistent => EstimateStatus::Inconsistent,
        }
    }
}

impl From<crate::jobs::targets::TargetStatus> for TargetStatus {
    fn from(s: crate::jobs::targets::TargetStatus) -> Self {
        use crate::jobs::targets::TargetStatus as S;
        match s {
            S::Ok => TargetStatus::Ok,
            S::Uncertain => TargetStatus::Uncertain,
            S::Inconsistent => TargetStatus::Inconsistent,
            S::Unconverged => TargetStatus::Unconverged,
        }
    }
}

impl EstimateStatus {
    /// The status of a wire number; unspecified or unknown numbers are `failed` (a client
    /// reading an answer from a newer server takes an estimate it does not know as unusable).
    pub fn status_of(n: i32) -> Status {
        match EstimateStatus::try_from(n) {
            Ok(EstimateStatus::Ok) => Status::Ok,
            Ok(EstimateStatus::Uncertain) => Status::Uncertain,
            Ok(EstimateStatus::Singular) => Status::Singular,
            Ok(EstimateStatus::Inconsistent) => Status::Inconsistent,
            _ => Status::Failed,
        }
    }
}

impl From<Option<JobGainsFrame>> for GainsFrame {
    fn from(f: Option<JobGainsFrame>) -> Self {
        match f {
            None => GainsFrame::Unspecified,
            Some(JobGainsFrame::Gradiometer) => GainsFrame::Gradiometer,
            Some(JobGainsFrame::Sensor1) => GainsFrame::Sensor1,
        }
    }
}

impl From<JobMethod> for Method {
    fn from(m: JobMethod) -> Self {
        match m {
            JobMethod::Euler => Method::Euler,
            JobMethod::Nonlinear => Method::Nonlinear,
            JobMethod::EulerWindow => Method::EulerWindow,
            JobMethod::Window => Method::Window,
        }
    }
}

impl From<Model> for CalibrationModel {
    fn from(m: Model) -> Self {
        match m {
            Model::Exact => CalibrationModel::Exact,
            Model::Linearized => CalibrationModel::Linearized,
            Model::Array => CalibrationModel::Array,
            Model::Offsets => CalibrationModel::Offsets,
            Model::Align => CalibrationModel::Align,
        }
    }
}
