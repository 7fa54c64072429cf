"""Sources of the FMI co-simulation plant models and how they are built (not built yet)."""
