"""Comparison layer: analytic references, common-grid resampling, errors, report, bench."""
