"""The fast-math flags every compiled (numba) kernel of the package is built with.

They live in a module of their own, so that the kernel modules that share them depend on these
few lines only: an edit of one kernel module no longer changes the ``KERNEL_DEPENDENCIES_SHA256``
of every other (``tests/test_kernel_cache.py``), and an edit here changes all of them, as it must,
since every kernel then compiles afresh.
"""

#: No NaN or inf ever enters the kernels' weights, features or activations, so max and min may
#: be vectorised freely and the sign of zero ignored; nothing is reassociated. Where every OVF
#: reads one feature block (per-map coupling without extra maps) each weight gets bit for bit the
#: arithmetic of the torch reference; where OVFs sum several blocks the order of the sums differs
#: and results agree to float32 rounding (about 1e-7).
NO_NAN_INF = {"nnan", "ninf", "nsz"}  # a set: numba takes no frozenset
