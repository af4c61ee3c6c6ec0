//! # vsloss-estimators
//!
//! Depth estimators for the vsloss workbench, one file each, all implementing
//! [`vsloss_core::DepthEstimator`]. Each is registered by name in [`Registry::builtin`]
//! and built from a TOML table of parameters.
//!
//! To add one: write `src/my_estimator.rs` with a config struct (serde, `Default`,
//! validated in its constructor) and a type implementing `DepthEstimator`, then add one
//! [`Registration`] line to [`Registry::builtin`] (or, from outside this crate,
//! [`Registry::register`]).

#![warn(missing_docs)]

pub mod active_sfm;
pub mod affine;
pub mod argmin_ls;
pub mod corke_flow;
mod error;
pub mod exact_ls;
pub mod focal_refinement;
pub mod kalman;
pub mod lsq;
pub mod paper_eq24;
pub mod robust_huber;
#[cfg(test)]
mod test_support;

pub use error::EstimatorError;

use serde::de::DeserializeOwned;
use vsloss_core::{DepthEstimator, EstimatorContext};

/// Builds an estimator from its TOML parameters and the run's context.
pub type BuildFn = fn(&toml::Table, &EstimatorContext) -> Result<Box<dyn DepthEstimator>, EstimatorError>;

/// One registered estimator.
#[derive(Clone, Copy)]
pub struct Registration {
    /// Name used in experiment files.
    pub name: &'static str,
    /// One-line description for `vsloss list`.
    pub summary: &'static str,
    /// Constructor.
    pub build: BuildFn,
}

impl std::fmt::Debug for Registration {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Registration").field("name", &self.name).finish()
    }
}

/// The set of estimators an experiment can name.
#[derive(Debug, Clone)]
pub struct Registry {
    entries: Vec<Registration>,
}

/// Reads an estimator's config struct from its TOML table (unknown keys rejected).
pub fn parse_config<T: DeserializeOwned>(name: &str, params: &toml::Table) -> Result<T, EstimatorError> {
    toml::Value::Table(params.clone()).try_into().map_err(|e: toml::de::Error| EstimatorError::Config {
        estimator: name.to_string(),
        reason: e.message().to_string(),
    })
}

/// Checks the context an estimator is built with: a finite positive focal length and
/// sampling period, non-negative noise levels, and one finite positive prior depth per
/// point. Errors name the `context.*` field.
pub fn validate_context(name: &str, ctx: &EstimatorContext) -> Result<(), EstimatorError> {
    if !(ctx.focal.is_finite() && ctx.focal > 0.0) {
        return Err(EstimatorError::invalid(
            name,
            "context.focal",
            format!("must be a finite number > 0 px, got {}", ctx.focal),
        ));
    }
    if !(ctx.sampling_period.is_finite() && ctx.sampling_period > 0.0) {
        return Err(EstimatorError::invalid(
            name,
            "context.sampling_period",
            format!("must be a finite number > 0 s, got {}", ctx.sampling_period),
        ));
    }
    if !(ctx.pixel_sigma.is_finite() && ctx.pixel_sigma >= 0.0) {
        return Err(EstimatorError::invalid(
            name,
            "context.pixel_sigma",
            format!("must be a finite number >= 0 px, got {}", ctx.pixel_sigma),
        ));
    }
    if !(ctx.odometry_sigma.is_finite() && ctx.odometry_sigma >= 0.0) {
        return Err(EstimatorError::invalid(
            name,
            "context.odometry_sigma",
            format!("must be a finite number >= 0, got {}", ctx.odometry_sigma),
        ));
    }
    if ctx.desired_depths.len() != ctx.n_points {
        return Err(EstimatorError::invalid(
            name,
            "context.desired_depths",
            format!("needs one depth per point ({}), got {}", ctx.n_points, ctx.desired_depths.len()),
        ));
    }
    if let Some(z) = ctx.desired_depths.iter().find(|z| !(z.is_finite() && **z > 0.0)) {
        return Err(EstimatorError::invalid(
            name,
            "context.desired_depths",
            format!("every prior depth must be a finite number > 0 m, got {z}"),
        ));
    }
    Ok(())
}

fn build_paper_eq24(p: &toml::Table, ctx: &EstimatorContext) -> Result<Box<dyn DepthEstimator>, EstimatorError> {
    Ok(Box::new(paper_eq24::PaperEq24::new(parse_config(paper_eq24::NAME, p)?, ctx)?))
}

fn build_exact_ls(p: &toml::Table, ctx: &EstimatorContext) -> Result<Box<dyn DepthEstimator>, EstimatorError> {
    Ok(Box::new(exact_ls::ExactLs::new(parse_config(exact_ls::NAME, p)?, ctx)?))
}

fn build_focal_refinement(p: &toml::Table, ctx: &EstimatorContext) -> Result<Box<dyn DepthEstimator>, EstimatorError> {
    Ok(Box::new(focal_refinement::FocalRefinement::new(parse_config(focal_refinement::NAME, p)?, ctx)?))
}

fn build_argmin_ls(p: &toml::Table, ctx: &EstimatorContext) -> Result<Box<dyn DepthEstimator>, EstimatorError> {
    Ok(Box::new(argmin_ls::ArgminLs::new(parse_config(argmin_ls::NAME, p)?, ctx)?))
}

fn build_robust_huber(p: &toml::Table, ctx: &EstimatorContext) -> Result<Box<dyn DepthEstimator>, EstimatorError> {
    Ok(Box::new(robust_huber::RobustHuber::new(parse_config(robust_huber::NAME, p)?, ctx)?))
}

fn build_kalman(p: &toml::Table, ctx: &EstimatorContext) -> Result<Box<dyn DepthEstimator>, EstimatorError> {
    Ok(Box::new(kalman::Kalman::new(parse_config(kalman::NAME, p)?, ctx)?))
}

fn build_corke_flow(p: &toml::Table, ctx: &EstimatorContext) -> Result<Box<dyn DepthEstimator>, EstimatorError> {
    Ok(Box::new(corke_flow::CorkeFlow::new(parse_config(corke_flow::NAME, p)?, ctx)?))
}

fn build_active_sfm(p: &toml::Table, ctx: &EstimatorContext) -> Result<Box<dyn DepthEstimator>, EstimatorError> {
    Ok(Box::new(active_sfm::ActiveSfm::new(parse_config(active_sfm::NAME, p)?, ctx)?))
}

impl Registry {
    /// Every estimator shipped with vsloss.
    pub fn builtin() -> Self {
        Registry {
            entries: vec![
                Registration {
                    name: paper_eq24::NAME,
                    summary: "the paper's closed form, eq. 24 as printed",
                    build: build_paper_eq24,
                },
                Registration {
                    name: exact_ls::NAME,
                    summary: "exact minimiser of criterion (19), linear in 1/z",
                    build: build_exact_ls,
                },
                Registration {
                    name: focal_refinement::NAME,
                    summary: "joint focal length and depths over the window (LM, Schur complement on f)",
                    build: build_focal_refinement,
                },
                Registration {
                    name: argmin_ls::NAME,
                    summary: "Gauss-Newton (argmin) on criterion (19) or on the multi-view reprojection error",
                    build: build_argmin_ls,
                },
                Registration {
                    name: robust_huber::NAME,
                    summary: "Huber loss on criterion (19) in 1/z, a QP solved by clarabel, for outliers",
                    build: build_robust_huber,
                },
                Registration {
                    name: kalman::NAME,
                    summary: "extended Kalman filter per point on [x, y, 1/z], odometry prediction",
                    build: build_kalman,
                },
                Registration {
                    name: corke_flow::NAME,
                    summary: "Corke's toolbox IBVS depthest: two-frame optical-flow least squares of 1/Z, smoothed",
                    build: build_corke_flow,
                },
                Registration {
                    name: active_sfm::NAME,
                    summary: "nonlinear inverse-depth observer (De Luca et al. 2008, active SfM form of Spica et al.)",
                    build: build_active_sfm,
                },
            ],
        }
    }

    /// Adds (or replaces) an estimator.
    pub fn register(&mut self, registration: Registration) {
        self.entries.retain(|r| r.name != registration.name);
        self.entries.push(registration);
    }

    /// The registered estimators, in registration order.
    pub fn entries(&self) -> &[Registration] {
        &self.entries
    }

    /// Looks an estimator up by name.
    pub fn get(&self, name: &str) -> Result<&Registration, EstimatorError> {
        self.entries.iter().find(|r| r.name == name).ok_or_else(|| EstimatorError::UnknownEstimator {
            name: name.to_string(),
            known: self.entries.iter().map(|r| r.name).collect::<Vec<_>>().join(", "),
        })
    }

    /// Builds the named estimator.
    pub fn build(
        &self,
        name: &str,
        params: &toml::Table,
        ctx: &EstimatorContext,
    ) -> Result<Box<dyn DepthEstimator>, EstimatorError> {
        (self.get(name)?.build)(params, ctx)
    }
}
