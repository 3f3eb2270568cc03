"""Devices: a phone registers once and gets a bearer token, kept only as its SHA-256 hash."""
