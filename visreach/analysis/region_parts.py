"""An image region in the scene's words: which scene parts a proved occlusion box shows at the frames
it was found on, and whether taking those parts out of the scene together does what masking the box
did. A pixel box alone says where in the image, not what in the scene; where masking saves the loop
and removing the parts does not, what the policy reacts to is how that part of the image looks (a
shading, a blend of parts at a distance), not the parts being there, and the verdict says so.
"""

from __future__ import annotations

import numpy as np

from .perturb import Rect

MIN_SHARE = 0.05  # a part named as shown in the box covers at least this share of its pixels

SAVED = "; removing {them} from the scene{together} saves it too"
NOT_SAVED = ("; removing {them} from the scene{together} does not (the loop still fails): what the policy reacts to "
             "is how that part of the image looks, not {whether} there")
NOT_REMOVABLE = "; {them} cannot be taken out of the scene"


def shown(labels: np.ndarray, names, box: Rect, min_share: float = MIN_SHARE) -> list[dict]:
    """The parts covering at least `min_share` of `box`'s pixels over the frames' labels [T, H, W]
    (indices into `names`), largest share first."""
    h, w = labels.shape[1:3]
    ys, xs = box.clip(h, w)
    cut = np.asarray(labels)[:, ys, xs]
    if cut.size == 0:
        return []
    share = np.bincount(cut.ravel(), minlength=len(names))[:len(names)] / cut.size
    rows = [{"part": names[k], "share": float(s)} for k, s in enumerate(share) if s >= min_share]
    return sorted(rows, key=lambda r: (-r["share"], r["part"]))


def listing(parts: list[str]) -> str:
    """'the grass', 'the grass and the edge lights', 'the a, the b and the c'."""
    said = [f"the {p}" for p in parts]
    return said[0] if len(said) == 1 else ", ".join(said[:-1]) + " and " + said[-1]


def shows_text(region: dict | None) -> str:
    """What follows the box in a proved occlusion verdict: ", which shows the grass (62%) and ... at the frames"."""
    rows = (region or {}).get("shows") or []
    if not rows:
        return ""
    return ", which shows " + listing([f"{r['part']} ({r['share']:.0%})" for r in rows]) + " at the frames"


def removal_text(region: dict | None) -> str:
    """What ends a proved occlusion verdict: whether removing the parts the box shows saved the loop too."""
    rows = (region or {}).get("shows") or []
    if not rows:
        return ""
    removed, outcome = region.get("removed") or [], region.get("outcome")
    if not removed:
        return NOT_REMOVABLE.format(them=listing([r["part"] for r in rows]))
    if outcome is None:  # the budget ran out before the rollout
        return ""
    many = len(removed) > 1
    them, together = listing(removed), " together" if many else ""
    if outcome["failed"]:
        return NOT_SAVED.format(them=them, together=together, whether="whether they are" if many else "whether it is")
    return SAVED.format(them=them, together=together)
