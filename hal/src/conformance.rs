//! The conformance suite every backend must pass (simulated, network, OpenHaptics).
//! Filled in by the HAL/simulator work (issue 3).
