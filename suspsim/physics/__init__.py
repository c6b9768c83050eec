"""Physics modules: parameters of each force term and the calls into its kernels."""
