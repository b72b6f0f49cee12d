//! One module per verb: each has its `Args` (clap) and `run`.
pub mod config;
pub mod demo;
pub mod experiment;
pub mod export;
pub mod inspect;
pub mod keygen;
pub mod learn;
pub mod plot;
pub mod record;
pub mod replay;
pub mod reproduce;
pub mod run;
pub mod serve;
