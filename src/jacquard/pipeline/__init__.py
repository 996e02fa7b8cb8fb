"""Running generation at scale: jobs, workers, executors, the manifest and the dataset card."""
