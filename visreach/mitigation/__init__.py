"""Fixing what a run found: BRT-labelled data, a runtime monitor, failure-driven retraining."""
