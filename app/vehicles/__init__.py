"""Vehicles: each device's cars and their natural frequency and damping kept across trips."""
