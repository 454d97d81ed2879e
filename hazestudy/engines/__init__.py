"""The reference engines (path tracer, discrete ordinates), the render-file format they share, and the per-pixel geometry."""
