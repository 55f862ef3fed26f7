"""Studies a user reruns: frequency sweep, achievable bound, robustness, fault scenarios."""
