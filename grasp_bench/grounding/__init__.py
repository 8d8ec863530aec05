"""Semantic grasping (the FineGrasp paper's pipeline, issue 19): a grounder turns a prompt and a camera
frame into a mask of the named object or part, any policy proposes grasps for the whole scene, and
``mask_filter`` keeps the grasps inside the mask. Grounders are plug-ins of the entry-point group
``grasp_bench.grounders`` (``registry``); docs/grounding.md describes the interface."""
