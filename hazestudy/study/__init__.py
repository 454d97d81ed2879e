"""The study: a preset as a plan of jobs, its tasks, where they run, and the pipeline over the stages."""
