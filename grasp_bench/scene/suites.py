"""The fixed benchmark suites: which objects each scene holds and how its seeds are derived."""

from __future__ import annotations

from dataclasses import dataclass

from grasp_bench.errors import SceneError
from grasp_bench.scene.spec import SceneSpec
from grasp_bench.seeding import drop_seed


@dataclass(frozen=True)
class Suite:
    """A named list of scenes (fixed object lists), each with a base seed for its drop poses."""

    name: str
    object_set: str
    scenes: tuple[tuple[str, ...], ...]
    base_seeds: tuple[int, ...]
    description: str

    def scene_spec(self, scene: int, seed: int = 0) -> SceneSpec:
        """The SceneSpec of scene ``scene`` (0-based) under evaluation seed ``seed``.

        Seed 0 is the canonical layout (the table in README); seed s > 0 drops the same objects from
        other poses (``grasp_bench.seeding.drop_seed``), so repeated seeds measure a policy over layouts,
        not one lucky arrangement.
        """
        if not isinstance(scene, int) or not 0 <= scene < len(self.scenes):
            raise SceneError(
                f"suite '{self.name}' has scenes 0..{len(self.scenes) - 1}; got {scene!r}"
            )
        if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
            raise SceneError(f"evaluation seeds are ints >= 0; got {seed!r}")
        return SceneSpec(
            object_set=self.object_set,
            objects=self.scenes[scene],
            seed=drop_seed(self.base_seeds[scene], seed),
            name=f"{self.name}-{scene}",
        )


# Five scenes of six objects, as the FineGrasp real-robot delicate-clutter table (5 scenes x 6 small
# objects). Every one of the 18 objects appears at least once; each scene mixes thin/flat items
# (key, hair clip, scissors) with round ones (lip balm, battery, cap) so no scene is trivially easy.
DELICATE = Suite(
    name="delicate",
    object_set="delicate",
    scenes=(
        ("lip_balm", "pen", "key", "eraser", "bottle_cap", "hair_clip"),
        ("aa_battery", "usb_stick", "scissors", "glue_stick", "die", "teaspoon"),
        ("marker", "small_screwdriver", "toothbrush", "earbud_case", "key", "lip_balm"),
        ("hand_cream_tube", "pliers", "aa_battery", "eraser", "hair_clip", "usb_stick"),
        ("pen", "die", "teaspoon", "bottle_cap", "glue_stick", "scissors"),
    ),
    base_seeds=(11, 23, 37, 41, 53),
    description="5 scenes x 6 small delicate objects (the FineGrasp real-robot delicate-clutter protocol)",
)

# The semantic-grasping suites (FineGrasp Tables IV and V; prompts in scene.grounding_suites). Object
# grounding: the paper's scene sizes (8, 9, 12, 11, 10 objects), the named target first, the clutter from
# the delicate objects (copied into the semantic set) and the other targets.
OBJECT_GROUNDING = Suite(
    name="object-grounding",
    object_set="semantic",
    scenes=(
        ("orange_duck", "pen", "key", "eraser", "bottle_cap", "die", "usb_stick", "hair_clip"),
        ("green_box", "aa_battery", "marker", "teaspoon", "glue_stick", "earbud_case", "key", "die", "lip_balm"),
        ("globe", "pen", "scissors", "bottle_cap", "usb_stick", "eraser", "aa_battery", "hair_clip", "die",
         "toothbrush", "small_screwdriver", "glue_stick"),
        ("lip_balm", "marker", "pen", "key", "aa_battery", "eraser", "glue_stick", "bottle_cap", "usb_stick", "die",
         "earbud_case"),
        ("metal_workpiece", "scissors", "teaspoon", "key", "aa_battery", "marker", "hair_clip", "eraser", "die",
         "bottle_cap"),
    ),
    base_seeds=(61, 67, 71, 73, 79),
    description="5 scenes of 8-12 objects, one named target each (FineGrasp object-grounding grasp)",
)
# Part grounding: each part object alone, dropped from a random orientation (a new one per seed).
PART_GROUNDING = Suite(
    name="part-grounding",
    object_set="semantic",
    scenes=(("hand_cream_tube",), ("cup",), ("toy_crane",), ("tiger_figurine",), ("pliers",)),
    base_seeds=(83, 89, 97, 101, 103),
    description="5 objects with named parts, random orientations (FineGrasp part-grounding grasp)",
)

SUITES: dict[str, Suite] = {s.name: s for s in (DELICATE, OBJECT_GROUNDING, PART_GROUNDING)}


def get_suite(name: str) -> Suite:
    """A suite by name; unknown names raise SceneError listing the known ones."""
    try:
        return SUITES[name]
    except KeyError:
        raise SceneError(f"unknown suite '{name}'; known suites: {', '.join(sorted(SUITES))}") from None
