"""The benchmarks: every number the project claims is printed by one of these modules.

Importing the package caps oneDNN's kernels at AVX2 (:func:`benchmarks.provenance.pin_kernel_isa`)
so that a seeded table reproduces on hosts with and without AVX-512; set ``ONEDNN_MAX_CPU_ISA``
yourself (e.g. ``DEFAULT``) to choose otherwise.
"""

from .provenance import pin_kernel_isa

pin_kernel_isa()
