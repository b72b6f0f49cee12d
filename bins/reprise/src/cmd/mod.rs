//! One module per verb: each has its `Args` (clap) and `run`.
pub mod learn;
pub mod reproduce;
pub mod record;
pub mod replay;
pub mod export;
pub mod inspect;
pub mod config;
pub mod run;
pub mod serve;
pub mod keygen;
pub mod experiment;
pub mod plot;
pub mod demo;
