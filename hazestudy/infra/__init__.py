"""Infrastructure: where files live, errors, libLLVM, the Mitsuba environment, progress, digests, argument types."""
