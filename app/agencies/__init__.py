"""Agencies: API keys that let a road agency read the unpublished, single-device anomalies."""
