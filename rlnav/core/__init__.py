"""Infrastructure every layer uses: atomic files, JSON values, process and torch settings, CPU
facts and the CPU-independent math (libm, portable_math). It imports no other part of rlnav."""
