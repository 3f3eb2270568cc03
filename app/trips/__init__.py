"""Trips: uploads (stored raw before the 202), their processing and their results."""
