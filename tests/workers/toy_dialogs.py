"""A toy visual dialog for GST's worker tests: each image's answers are written in its region features."""

import random

import torch

THINGS = ["mug", "bowl", "apple"]


def toy_world(
    n_images: int, seed: int, colors: list[str], n_options: int = 0
) -> tuple[dict[int, torch.Tensor], list[dict]]:
    """Image i shows one thing of THINGS per region, each in a colour drawn from ``colors``; its gold
    dialog asks for each thing's colour ("what color is the mug ?" / "it is red").

    Returns ``(regions, dialogs)``: regions maps an image id to a (len(THINGS), len(colors) +
    len(THINGS)) tensor, one-hot colour then one-hot thing per row. With ``n_options``, each round
    also carries VisDial's answer ``options`` (every colour's answer, then fillers up to
    ``n_options``, shuffled) and the true answer's ``gt_index``.
    """
    rng = random.Random(seed)
    regions, dialogs = {}, []
    for image_id in range(n_images):
        picked = [rng.randrange(len(colors)) for _ in THINGS]
        feats = torch.zeros(len(THINGS), len(colors) + len(THINGS))
        for k, c in enumerate(picked):
            feats[k, c], feats[k, len(colors) + k] = 1.0, 1.0
        regions[image_id] = feats
        rounds = []
        for k, c in enumerate(picked):
            truth = f"it is {colors[c]}"
            r = {"question": f"what color is the {THINGS[k]} ?", "answer": truth}
            if n_options:
                options = [f"it is {col}" for col in colors]
                options += [f"option {j}" for j in range(n_options - len(colors))]
                rng.shuffle(options)  # draws from rng: later images' colours depend on n_options
                r |= {"options": options, "gt_index": options.index(truth)}
            rounds.append(r)
        dialogs.append({"image_id": image_id, "caption": "a table with things", "rounds": rounds})
    return regions, dialogs
