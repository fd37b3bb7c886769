"""Rerun recordings of runs, campaigns and the report, with their blueprints."""
