"""pavetrace: road profiles, speed bumps and potholes from the phones of ordinary drivers."""
