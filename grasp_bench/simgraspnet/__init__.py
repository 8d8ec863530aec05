"""SimGraspNet: GraspNet-1Billion-style labels, scenes and training on the benchmark's own objects.

* :mod:`.labels`: dense per-object force-closure labels (300 views x 12 angles x 4 depths), cached.
* :mod:`.scenes`: clutter piles rendered from many views with graspness (scene- and instance-level),
  collision masks and economic labels (``grasp-bench dataset make``).
* :mod:`.train`: GSNet / EconomicGrasp / FineGrasp training (``grasp-bench train``).
* :mod:`.score`: offline objectness / graspness scores of a checkpoint (``grasp-bench checkpoint score``).

Nothing heavy is imported here; import the submodules.
"""
