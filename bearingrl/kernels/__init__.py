"""The numba kernels of the ``fused`` backends: the simulator step, the greedy planner and the tree.

CPU only, float32. Nothing here is imported unless a fused backend is used
(``Simulator(backend="fused")``, ``GreedyPolicy(backend="fused")``, ``MCTSPolicy(backend="fused")``), so importing
``bearingrl.sim`` or ``bearingrl.policies`` does not import numba; this ``__init__`` imports
nothing. The modules, each importing only those above it:

- ``fastmath``: the numba options (``FAST``, ``STRICT``, ``INLINE``, ``CACHE``), the float32
  constants, and vectorisable ``fast_log``, ``fast_exp``, ``fast_sincos_2pi``,
  ``fast_abs_atan2`` and ``fmax``;
- ``rng``: the counter-based random numbers (``uniform``, ``uniform_open``, ``normals``,
  ``env_key``) and the streams of both kernels;
- ``params``: the parameter vectors every kernel reads (``pack_params``, indexed by ``FP`` and
  ``IP``), the sensor codes, the support check (``unsupported_reason``), ``as_numpy``;
- ``world``: one env's seeker and target step, its measurement, and the sensor's
  log-likelihood of one particle (shared by both kernels);
- ``filter``: the particle passes of a filter step (predict and weight, resampling, injection);
- ``summary``: the belief summaries of the new particles (counts, entropy, belief, table row);
- ``step``: the simulator kernel and its torch glue (``FusedStep``, ``materialise_noise``);
- ``planner``: the greedy planner kernel and its torch glue (``FusedPlanner``);
- ``tree``: the tree planner's search as one kernel (``FusedTree``, ``MCTSPolicy(backend="fused")``),
  over ``planner``'s passes.

The kernels compile on their first call and numba caches them on disk (the tree's excepted:
``tree``), in ``__pycache__``
next to these files (``BEARINGRL_NUMBA_CACHE=0`` turns that off). numba checks only the
timestamp of the file that defines a cached function, not of the files its callees live in,
so ``fastmath.drop_stale_cache`` (run on import) keeps a stamp of all these modules' sources
and drops the whole cache when any of them changed.
"""
