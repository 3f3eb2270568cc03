"""Anomalies: every trip's detections merged into public road features, queried by bounding box."""
