"""The contact passes as fused kernels: one compiled loop per pass in place of XLA's
tens of kernels per pass (``[contact] kernel``).

* :mod:`.build` compiles the C++ sources next to this file with the system's C++
  compiler at first use into JAXDEM_CACHE_DIR/kernels, loads them and registers them as
  XLA FFI targets (CPU; the pair and wall passes also for CUDA, built with nvcc).
* :mod:`.laws` says which laws a kernel covers and packs the pair constants into the
  table the kernels read.
* :mod:`.pair_kernel` calls the pair kernel; :func:`jaxdem.engine.pairs.pair_pass`
  routes through it with derivatives from the XLA pass (``jax.custom_jvp``).
* :mod:`.wall_kernel` calls the walls' kernel (walls.cc: planes, rectangles, polygons) for
  :func:`jaxdem.engine.wall_pass.wall_pass`, with derivatives from the XLA pass.
* :mod:`.neighbor_kernel` rebuilds the neighbour lists (neighbors.cc) for
  :func:`jaxdem.engine.step.rebuild_lists`: the lists jax-md's cell list gives, sorted.
* :mod:`.agreement` holds a platform's kernel against its XLA reference on one state.
* :mod:`.body_kernel` runs the rigid clumps' per-step work (bodies.cc) for
  :mod:`jaxdem.engine.clump_step`, with derivatives from the XLA references.
"""
