"""Published frame-wise gesture segmentation numbers on JIGSAWS Suturing, printed beside ours.

All are on the real release's Suturing task (39 trials, 8 surgeons, 10 gestures), in percent. Where a
number was read in another paper's table or in a copy of the table rather than in the paper itself,
``source`` says so ("as reported by ..."). The architecture surgeme trains, MS-TCN (Abu Farha and Gall,
CVPR 2019), has no JIGSAWS results of its own.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Reference:
    method: str
    source: str
    inputs: str
    protocol: str
    accuracy: float | None
    edit: float | None
    f1: tuple[float, float, float] | None = None
    """F1@{10, 25, 50}; None where the paper reports none."""


LEA_2016 = "Lea, Vidal, Reiter and Hager, ECCV 2016 Workshops"
REFERENCES: tuple[Reference, ...] = (
    Reference(
        "TCN",
        f"{LEA_2016}, Table 1 (as reported by copies of the table)",
        "kinematics",
        "LOUO",
        79.6,
        85.8,
    ),
    Reference(
        "LC-SC-CRF (Lea et al., ICRA 2016)", f"as reported by {LEA_2016}", "kinematics", "LOUO", 83.4, 76.8
    ),
    Reference(
        "Bidirectional LSTM (DiPietro et al., MICCAI 2016)",
        f"as reported by {LEA_2016}",
        "kinematics",
        "LOUO",
        83.3,
        81.1,
    ),
    Reference(
        "G-MS-TCRNet + WFR + HI",
        "Goldbraikh et al., Pattern Recognition 2024, Table 7 (as reported by a copy of the table)",
        "kinematics (14 variables)",
        "LOUO",
        86.4,
        90.5,
        (94.1, 93.6, 87.0),
    ),
    Reference(
        "TCN",
        f"{LEA_2016}, Table 1 (as reported by copies of the table)",
        "video (supervised Spatial CNN features)",
        "LOUO",
        81.4,
        83.1,
    ),
    Reference("ST-CNN (Lea et al.)", f"as reported by {LEA_2016}", "video (supervised)", "LOUO", 77.7, 68.0),
    Reference(
        "TricorNet (Ding and Xu, 2017)",
        "as reported by a copy of its Table 3",
        "video (Lea's Spatial CNN features)",
        "LOUO",
        82.9,
        86.8,
    ),
    Reference(
        "MS-TCN",
        "as reported by Goldbraikh et al., Pattern Recognition 2024, Table 10",
        "video",
        "not stated",
        78.9,
        85.8,
    ),
    Reference(
        "CMS-TCN (Agarwal, Pradeep and Sinha, SPCOM 2022)",
        "abstract, as reported by index pages",
        "video (fine-tuned supervised features)",
        "not stated",
        89.8,
        91.5,
    ),
    Reference(
        "Motion invariants + video (Atoum et al., arXiv 2503.15647, 2025)",
        "abstract",
        "video + kinematics",
        "not stated",
        90.3,
        None,
    ),
)
