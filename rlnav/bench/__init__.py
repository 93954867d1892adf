"""``rlnav bench``: speed and memory of the pipeline's stages, of BC's data loading, of learning
and of long runs (soak)."""
