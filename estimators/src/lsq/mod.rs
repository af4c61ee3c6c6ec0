//! The least-squares layer the iterative estimators share: the Schur-complement solver of
//! arrowhead normal equations ([`schur`]), a bounded robust Levenberg-Marquardt loop that is
//! also an argmin solver ([`lm`]), and the exact one-dimensional Huber solve ([`huber`]).

pub mod huber;
pub mod lm;
pub mod schur;
