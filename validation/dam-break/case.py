"""Dam break: the surge front of a collapsing water column (scene ``dam-break``) against the
measurements of Martin & Moyce (1952), the table that ships with the package."""

from warp_sphdem.validate import Check, run_scene

NAME = "dam-break"
TITLE = "dam-break surge front vs Martin & Moyce (1952)"
RESOLUTIONS = ("ci", "coarse")  # a/d = 8, 16
DEFAULT_CPU = "ci"
DEFAULT_GPU = "coarse"
REFERENCE = "Martin & Moyce (1952), Phil. Trans. R. Soc. A 244:312-324, Table 2 (surge front Z(T))"
# Z = x/a: the front is the foremost particle plus half a spacing, so it is located to about one spacing
# (d/a = 1/8 at ci); 0.2 is that plus the experiment's own early lag (gate release, Martin & Moyce 1952)
RMS_TOLERANCE = 0.2
MAX_TOLERANCE = 0.4


def run(resolution, device):
    m = run_scene("dam-break", resolution, device)["metrics"]
    note = f"{m.get('front_points_compared')} table points, T = 0.41-3.33"
    return [Check("front_rms_error", m.get("front_rms_error"), REFERENCE, RMS_TOLERANCE, "max", unit="a",
                  kind="published data", note=note),
            Check("front_max_error", m.get("front_max_error"), REFERENCE, MAX_TOLERANCE, "max", unit="a",
                  kind="published data", note=note)]
