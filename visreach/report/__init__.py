"""The failure report: figures, HTML and JSON built from the analysis of a run."""
