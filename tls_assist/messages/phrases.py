"""The template dictionaries: one entry per light state and per sign class, each a list of paraphrases.

An empty list means "say nothing" for that class. ``paper`` follows the paper's wording ("Red light ahead, stop
the vehicle!", "Limit speed to 30 km/h."); ``lmdrive`` reuses the sentences LMDrive was trained on
(``leaderboard/leaderboard/envs/instruction_dict.json``), so its notices stay in the agent's distribution.
"""

from __future__ import annotations


def _lmdrive_light(colour: str) -> list[str]:
    """LMDrive's eight paraphrases of ids 57 (red), 58 (green) and 59 (yellow): one sentence, colour swapped."""
    return [
        f"Be mindful of the {colour} light ahead.",
        f"Please watch out for the {colour} light up ahead.",
        f"{colour.capitalize()} light ahead.",
        f"Watch for the {colour} light up front.",
        f"Please be alert of the {colour} traffic signal ahead.",
        f"Please be aware of the {colour} traffic signal directly in front of you.",
        f"Just a heads up, there's a {colour} light ahead.",
        f"Attention is required for the {colour} light ahead.",
    ]


PAPER: dict[str, dict[str, list[str]]] = {
    "lights": {
        "red": ["Red light ahead, stop the vehicle!"],
        "yellow": ["Yellow light ahead, slow down and prepare to stop!"],
        "green": ["Green light ahead, proceed with caution."],
        "off": ["Traffic light ahead is off, proceed with caution."],
        "none": [],
    },
    "signs": {
        "stop": ["Stop sign ahead, come to a complete stop."],
        "yield": ["Yield sign ahead, give way to other traffic."],
        "speed_30": ["Limit speed to 30 km/h."],
        "speed_60": ["Limit speed to 60 km/h."],
        "speed_90": ["Limit speed to 90 km/h."],
        "none": [],
    },
}

LMDRIVE: dict[str, dict[str, list[str]]] = {
    "lights": {
        "red": _lmdrive_light("red"),  # id 57
        "yellow": _lmdrive_light("yellow"),  # id 59
        "green": _lmdrive_light("green"),  # id 58
        "off": [],  # LMDrive's planner gives no notice for an unknown/off light
        "none": [],
    },
    "signs": {
        # LMDrive's data has no sign notices; the nearest in-distribution instructions stand in where one exists.
        "stop": ["Please halt your vehicle immediately."],  # id 62
        "yield": ["Please decelerate immediately."],  # id 61
        "speed_30": ["Limit speed to 30 km/h."],
        "speed_60": ["Limit speed to 60 km/h."],
        "speed_90": ["Limit speed to 90 km/h."],
        "none": [],
    },
}

PHRASE_BANKS: dict[str, dict[str, dict[str, list[str]]]] = {"paper": PAPER, "lmdrive": LMDRIVE}
