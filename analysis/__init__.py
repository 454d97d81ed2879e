"""Analysis side of hazestudy: pure functions of arrays (model, calibration, metrics);
reading and writing happens at the edges (:mod:`analysis.exr`, the report)."""
