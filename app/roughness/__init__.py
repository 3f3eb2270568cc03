"""The roughness layer: every processed trip's IRI of 100 m stretches merged per stretch of road."""
