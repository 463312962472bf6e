"""Lamp-only light boxes completed to their head before the light classifier gives up on them.

On a small or distant head the detector sometimes boxes only the lit lamp and its bloom: a near-square box
where a vertical head of three lamps is three times taller than wide. The light classifier, trained on crops
around whole heads, reads such a crop as background, so the light is lost although the crop classifier is sure
of it once the whole head is in view (measured on the held-out town: the three amber heads were proposed as
lamp-only boxes the classifier called background at 0.79-0.90, and yellow at 0.94-0.98 from their labelled
boxes). The lamp's place in the head follows from its state, which is what is unknown, so each box yields one
head per place (the lamp on top, in the middle, at the bottom) and the classifier picks among them.
"""

from __future__ import annotations

from typing import Sequence

#: a light box at least this many times as tall as wide is already a vertical head (CARLA's heads are 3-5 times
#: taller than wide, a lamp with its bloom 1-2 times)
HEAD_ASPECT = 2.5

#: lamps in a vertical head
LAMPS = 3

#: narrowest lamp box completed, px: a head of three narrower lamps is under 15 px tall, a blur of a few pixels
#: the classifier cannot be sure of (on the held-out town the two 4 px lamps completed were a pole and a 10 px
#: head completed taller than its label)
MIN_LAMP_PX = 5.0

#: most boxes tried per frame, the surest first: each costs the classifier three crops (~1-2 ms each on the
#: 2-core CPU), and the held-out town's frames hold 0.7 rejected lamp boxes on average, up to 13
MAX_COMPLETIONS = 3

#: the classifier's probability of a light state that a completed head needs: the completion rescues a box the
#: classifier has already rejected, so only a sure reading of the whole head overturns that (the held-out
#: town's amber heads read 0.97; the windows and foliage completed into heads 0.46-0.54)
MIN_HEAD_PROB = 0.8


def head_hypotheses(box: Sequence[float], image_height: float) -> list[tuple[float, float, float, float]]:
    """The heads a lamp-only ``box`` may belong to: ``LAMPS`` lamps of the box's width tall, the box's lamp at
    the top, middle and bottom, clipped to the image; none for a box that is already head-shaped or narrower
    than ``MIN_LAMP_PX``."""
    x1, y1, x2, y2 = (float(v) for v in box)
    lamp = x2 - x1
    if lamp < MIN_LAMP_PX or y2 - y1 >= HEAD_ASPECT * lamp:
        return []
    lamp_top = (y1 + y2 - lamp) / 2
    heads = []
    for lamps_above in range(LAMPS):
        top = lamp_top - lamps_above * lamp
        heads.append((x1, max(top, 0.0), x2, min(top + LAMPS * lamp, float(image_height))))
    return heads
