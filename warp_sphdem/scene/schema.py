"""The scene schema: one dataclass per TOML table, SI units throughout.

Defaults are the paper's Table 1 where it gives a value (soil: e = 0.5, k = 1000 N/m, mu = 0.57,
lambda = 0.9, d = 3 mm, 2600 kg/m3; water: 1000 kg/m3, 3 mm particles; ISPH relaxation alpha = 0.01).
Each field carries its allowed range; :mod:`warp_sphdem.scene.config` enforces it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from warp_sphdem.scene.config import SceneError

from warp_sphdem.scene.config import field_spec as F

__all__ = [
    "SceneInfo", "Modules", "Outlet", "CylinderWall", "Domain", "Soil", "Supply", "Water", "Coupling", "TimeControl", "Region",
    "Output", "Scene", "PHASES",
]

PHASES = ("soil", "water")
WALL_NAMES = ("x-", "x+", "y-", "y+", "z-", "z+")


@dataclass
class SceneInfo:
    name: str = F("unnamed", doc="scene name")
    description: str = F("", doc="one-line description")
    metrics: list[str] = F(default_factory=list, doc="metric plugins evaluated during the run")
    seed: int = F(1, lo=0, hi=2**31 - 1, doc="random seed for placement jitter and size spread")
    numbering: str = F("cell", choices=("cell", "regions"),
                       doc="slot order of each phase's particles: 'cell' (cubes of the phase's spacing, z slowest: "
                           "a grain's partners sit in nearby rows, which the contact kernel reads faster) or "
                           "'regions' (the regions' order: slot = id)")


@dataclass
class Modules:
    """Physics switches. Only what a scene switches on is allocated and launched."""
    gravity: bool = F(True)
    dem: bool = F(False, doc="soil contacts (spring-dashpot, Coulomb friction, rotation)")
    cohesion: bool = F(False, doc="liquid-bridge cohesion (paper eq. 29); needs dem")
    rolling_friction: bool = F(False, doc="Fukumoto rolling friction (paper eq. 28); needs dem")
    sph: bool = F(False, doc="incompressible SPH water")
    coupling: bool = F(False, doc="SPH-DEM interaction forces and porosity; needs dem and sph")
    turbulence: bool = F(False, doc="Smagorinsky eddy viscosity; needs sph")

    def validate(self, src, prefix):
        for dep, need in (("cohesion", ("dem",)), ("rolling_friction", ("dem",)),
                          ("coupling", ("dem", "sph")), ("turbulence", ("sph",))):
            if getattr(self, dep):
                for n in need:
                    if not getattr(self, n):
                        raise SceneError(f"{src}: {prefix}.{dep}: requires {prefix}.{n} = true")

    def active(self) -> list[str]:
        return [n for n in ("gravity", "dem", "cohesion", "rolling_friction", "sph", "coupling", "turbulence")
                if getattr(self, n)]


@dataclass
class Outlet:
    """An opening in the floor (z = domain.lo[2]) through which particles leave the domain."""
    shape: str = F("none", choices=("none", "rect"))
    center: list[float] = F(default_factory=lambda: [0.0, 0.0], length=2, unit="m", doc="x, y of the centre")
    size: list[float] = F(default_factory=lambda: [0.0, 0.0], length=2, lo=0.0, hi=1e4, unit="m",
                          doc="width in x and y")
    open_time: float = F(0.0, lo=0.0, hi=1e6, unit="s",
                         doc="the opening is solid floor until this time (lets a fill settle)")


@dataclass
class CylinderWall:
    """A vertical cylindrical wall (inside is the container) that can be lifted, e.g. the repose test."""
    center: list[float] = F(default_factory=lambda: [0.0, 0.0], length=2, lo=-1e6, hi=1e6, unit="m")
    radius: float = F(0.025, lo=0.0, hi=1e6, lo_open=True, unit="m")
    height: float = F(0.1, lo=0.0, hi=1e6, lo_open=True, unit="m", doc="height of the wall above its base")
    base: float = F(0.0, lo=-1e6, hi=1e6, unit="m", doc="z of the wall's lower edge at t = 0")
    lift_start: float = F(0.0, lo=0.0, hi=1e6, unit="s", doc="time the lift begins")
    lift_speed: float = F(0.0, lo=0.0, hi=1e3, unit="m/s", doc="upward speed once lifted")
    friction: float = F(0.57, lo=0.0, hi=10.0)


@dataclass
class Domain:
    lo: list[float] = F(default_factory=lambda: [0.0, 0.0, 0.0], length=3, lo=-1e6, hi=1e6, unit="m")
    hi: list[float] = F(default_factory=lambda: [1.0, 1.0, 1.0], length=3, lo=-1e6, hi=1e6, unit="m")
    gravity: list[float] = F(default_factory=lambda: [0.0, 0.0, -9.81], length=3, lo=-1e3, hi=1e3, unit="m/s^2")
    walls: list[str] = F(default_factory=lambda: ["x-", "x+", "y-", "y+", "z-"], choices=WALL_NAMES,
                         doc="box faces that are solid walls; particles crossing an open face are retired")
    wall_friction: float = F(0.57, lo=0.0, hi=10.0, doc="Coulomb friction coefficient against walls")
    wall_restitution: float = F(-1.0, lo=-1.0, hi=1.0, doc="wall restitution; -1 means the soil's")
    outlet: Outlet = field(default_factory=Outlet)
    cylinders: list[CylinderWall] = field(default_factory=list)

    def validate(self, src, prefix):
        for a in range(3):
            if not self.hi[a] > self.lo[a]:
                raise SceneError(f"{src}: {prefix}.hi[{a}]: must exceed {prefix}.lo[{a}] = {self.lo[a]:g} m")
        o = self.outlet
        if o.shape == "rect":
            for a in range(2):
                if o.size[a] <= 0.0:
                    raise SceneError(f"{src}: {prefix}.outlet.size[{a}]: must be > 0 m for a rect outlet")
                if o.center[a] - 0.5 * o.size[a] < self.lo[a] - 1e-12 or o.center[a] + 0.5 * o.size[a] > self.hi[a] + 1e-12:
                    raise SceneError(f"{src}: {prefix}.outlet: opening must lie inside the floor "
                                     f"[{self.lo[a]:g}, {self.hi[a]:g}] m along axis {a}")

    @property
    def extent(self):
        return [self.hi[a] - self.lo[a] for a in range(3)]


@dataclass
class Soil:
    """DEM soil (paper section 3.4-3.6, Table 1)."""
    density: float = F(2600.0, lo=1.0, hi=3e4, unit="kg/m^3")
    diameter: float = F(0.003, lo=1e-6, hi=10.0, unit="m", doc="particle diameter d_s")
    diameter_spread: float = F(0.0, lo=0.0, hi=0.5, doc="relative half-width of a uniform size distribution")
    restitution: float = F(0.5, lo=0.01, hi=0.99, doc="coefficient of restitution e (eq. 26)")
    stiffness: float = F(1000.0, lo=1e-3, hi=1e12, unit="N/m", doc="normal spring constant k (eq. 24)")
    tangential_stiffness_ratio: float = F(1.0, lo=0.0, hi=10.0, doc="k_t / k_n")
    friction: float = F(0.57, lo=0.0, hi=10.0, doc="Coulomb friction coefficient mu (eq. 25)")
    rolling_friction: float = F(0.9, lo=0.0, hi=5.0, doc="Fukumoto rolling coefficient lambda (eq. 28)")
    kappa: float = F(7.0, lo=0.0, hi=1e4, doc="cohesion conversion factor kappa (eq. 29); 7 is the paper's section 4.2 "
                     "calibration repeated with this code (validation/wet-column/ at seed), Table 1's 15 that of the paper's own "
                     "implementation")
    kappa_reference_diameter: float = F(0.0, lo=0.0, hi=10.0, unit="m",
                                        doc="0: kappa as given. > 0: kappa holds at this grain diameter and the "
                                            "factor used is kappa * diameter / kappa_reference_diameter, which keeps "
                                            "the bulk tensile strength of the wet soil the same at every resolution "
                                            "(Soil.kappa_effective)")
    water_content: float = F(0.05, lo=0.0, hi=1.0, doc="mass of water per mass of solids")
    surface_tension: float = F(0.0728, lo=0.0, hi=10.0, unit="N/m")
    contact_angle: float = F(0.0, lo=0.0, hi=math.pi / 2, unit="rad")
    # 0 by default: a submerged grain has no air-water interface, hence no meniscus and no capillary
    # suction (Mitarai & Nori 2006, Adv. Phys. 55, 1-45, sec. 2: cohesion vanishes when the pores are
    # filled; the suction stress of Lu & Likos 2006 is zero at full saturation)
    saturated_cohesion_factor: float = F(0.0, lo=0.0, hi=1.0,
                                         doc="cohesion of saturated soil relative to unsaturated (section 5.2)")
    contact_capacity: int = F(32, lo=4, hi=64, doc="neighbour-list entries per particle: partners within "
                                                 "r_i + r_j + skin plus bridged pairs (history kept per entry)")
    neighbor_skin: float = F(0.15, lo=0.01, hi=1.0, doc="Verlet-list skin as a fraction of d: the list is rebuilt "
                                                       "when a particle has moved half of it")
    settle_time: float = F(0.0, lo=0.0, hi=100.0, unit="s",
                           doc="dry pre-settle: before t = 0 the soil alone falls onto a closed floor for this "
                               "long and is brought to rest; the water is then placed in the pores of the "
                               "settled bed (deposit, then flood, as a laboratory box is prepared)")

    def validate(self, src, prefix):
        k = self.kappa_effective
        if k > 1e4:
            raise SceneError(f"{src}: {prefix}.kappa_reference_diameter: gives kappa {k:.3g} = kappa * diameter / "
                             f"kappa_reference_diameter; allowed: up to 1e4, i.e. kappa_reference_diameter >= "
                             f"{self.kappa * self.diameter / 1e4:.3g} m")

    @property
    def kappa_effective(self) -> float:
        """The factor on the bridge force that the solver uses.

        A bridge's force at contact is about 2 pi R gamma (Lian et al. 1993), so at a given kappa it grows
        like d while the bulk tensile strength of the pendular packing, Rumpf's (1958) sigma_t =
        (1 - n) / n * k * F / d^2 (n porosity, k coordination), falls like 1 / d. Coarse-graining rules
        that keep a cohesive packing's bulk response independent of the grain size scale the adhesive
        force with d^2 (Thakur, Ooi & Ahmadian, "Scaling of discrete element model parameters for
        cohesionless and cohesive solid", Powder Technology, 2016), i.e. kappa with d.
        With ``kappa_reference_diameter`` set, kappa therefore scales with ``diameter`` from the value it
        has at that reference: a preset with grains twice as large gets twice the kappa and the same
        sigma_t. Read the other way, a DEM grain of diameter d standing for a real sand of d50 has kappa =
        d / d50 with a reference diameter of d50 (kappa = 1 there).
        """
        if self.kappa_reference_diameter > 0.0:
            return self.kappa * self.diameter / self.kappa_reference_diameter
        return self.kappa


@dataclass
class Supply:
    """Groundwater supply (``warp_sphdem/solvers/supply.py``): water that left through the outlet re-enters, up to
    the water table ``level``. ``region = "walls"``: in strips of ``width`` along ``walls``, as the aquifer
    behind the wall would refill them (a constant head there). ``region = "box"``: over the box's whole
    footprint, the groundwater rising from below (rising at ``rise`` m/s in each on-window), as in the
    model tests that raise and lower the water in the chamber through the breakage (Sato & Kuwano 2009,
    Seisan Kenkyu 61(4); Kuwano group, ICSMGE 2013 TC204, supply point "Opening"); with ``close_outlet``
    the floor outlet is shut while the supply is on, so the water drains only between on-windows. With
    ``period`` > 0 it runs for ``duration`` of each period: the repeated water supply of those tests (a
    chamber of the paper's 300 x 200 x 50 mm, about 100 cc a cycle, repeated until the cavity reaches the
    surface). No supply when ``region`` is "walls" and ``walls`` is empty."""
    walls: list[str] = F(default_factory=list, choices=("x-", "x+", "y-", "y+"),
                         doc="side walls along which water re-enters (region = 'walls'); empty: no supply")
    region: str = F("walls", choices=("walls", "box"),
                    doc="'walls': strips along `walls`; 'box': the whole footprint, the table raised from below")
    rise: float = F(0.0, lo=0.0, hi=1e3, unit="m/s",
                    doc="rate at which the supplied level climbs from the floor in each on-window, up to "
                        "`level`; 0: `level` at once")
    close_outlet: bool = F(False, doc="shut the floor outlet while the supply is on (inflow through the "
                                      "breakage: no outflow then); it reopens between on-windows")
    level: float = F(0.0, lo=0.0, hi=1e6, unit="m", doc="water table the supply holds (in the strips or the box), above domain.lo[2]")
    width: float = F(0.0, lo=0.0, hi=1e6, unit="m", doc="strip width from the wall; 0: two pore-water spacings")
    start: float = F(0.0, lo=0.0, hi=1e6, unit="s", doc="time the supply begins")
    period: float = F(0.0, lo=0.0, hi=1e6, unit="s", doc="0: continuous; > 0: on for `duration` of each period")
    duration: float = F(0.0, lo=0.0, hi=1e6, unit="s", doc="on-time within each period (period > 0)")
    reserve: float = F(0.0, lo=0.0, hi=1e3, unit="m^3",
                       doc="water held outside the domain for the supply, beyond the water that leaves through "
                           "the outlet (lets the level rise above the initial water table); particles of "
                           "rho_f d^3 each, inactive until placed")

    @property
    def enabled(self) -> bool:
        return bool(self.walls) or self.region == "box"

    def validate(self, src, prefix):
        if self.region == "box" and self.walls:
            raise SceneError(f"{src}: {prefix}.walls: not used with {prefix}.region = 'box' (the whole "
                             f"footprint); allowed: [] there")
        if not self.enabled and (self.level > 0.0 or self.reserve > 0.0 or self.period > 0.0 or self.rise > 0.0
                                 or self.close_outlet):
            raise SceneError(f"{src}: {prefix}.walls: names no wall, so the supply's other keys do nothing; "
                             f"allowed: a list of x-, x+, y-, y+ (or {prefix}.region = 'box')")
        if self.enabled and self.level <= 0.0:
            raise SceneError(f"{src}: {prefix}.level: must be > 0 m when the supply is on "
                             f"({prefix}.walls or {prefix}.region = 'box')")
        if self.period > 0.0 and not 0.0 < self.duration <= self.period:
            raise SceneError(f"{src}: {prefix}.duration: must be in (0, period = {self.period:g}] s when "
                             f"{prefix}.period > 0")


@dataclass
class Water:
    """ISPH water (paper section 3.2-3.3)."""
    density: float = F(1000.0, lo=1.0, hi=3e4, unit="kg/m^3")
    kinematic_viscosity: float = F(1.0e-6, lo=0.0, hi=10.0, unit="m^2/s")
    spacing: float = F(0.003, lo=1e-6, hi=10.0, unit="m", doc="initial particle spacing d; kernel radius 2.4 d")
    relaxation: float = F(0.01, lo=0.0, hi=1.0, doc="stabilised-ISPH density relaxation alpha (eq. 19)")
    # float32 CG: below 1e-8 the recursive residual the solver stops on has long parted from the true one
    # (|b - K p| / |b| stays near 2e-6, docs/extremes.md); tolerances below 1e-6 run with a run warning
    ppe_tolerance: float = F(1e-6, lo=1e-8, hi=1e-1,
                             doc="CG relative residual tolerance; in float32 the true residual does not fall "
                                 "much below 1e-6, so smaller values cost iterations without changing the "
                                 "pressure (a run warning says so)")
    ppe_max_iterations: int = F(500, lo=1, hi=100000)
    neighbor_capacity: int = F(80, lo=16, hi=512,
                               doc="neighbour-list entries per water particle (particles within the kernel "
                                   "radius 2.4 d, itself included: 57 on the initial lattice); a run that "
                                   "exceeds it stops and names the count it needed")
    ppe_preconditioner: str = F("auto", choices=("auto", "multigrid", "jacobi"),
                                doc="CG preconditioner of the PPE: 'multigrid' one aggregation cycle over the "
                                    "neighbour grid's cells (warp_sphdem/solvers/multigrid.py), 'jacobi' the diagonal, "
                                    "'auto' multigrid from 300,000 water particles on a GPU and 4,000 on the CPU; the same "
                                    "tolerance, so the same accuracy, at a different cost")
    free_surface_threshold: float = F(0.95, lo=0.5, hi=1.0,
                                      doc="number-density ratio below which a particle is free surface (P = 0)")
    smagorinsky: float = F(0.12, lo=0.0, hi=1.0, doc="Smagorinsky constant C_s")
    gradient_correction: bool = F(True, doc="first-order kernel gradient correction of grad P (Bonet & Lok "
                                            "1999); false: plain eq. 13")
    wall_pressure: str = F("mirror", choices=("mirror", "extrapolated"),
                           doc="wall/dummy particle pressure: 'mirror' P_i + hydrostatic/Neumann offset per pair; "
                               "'extrapolated' Adami, Hu & Adams 2012 eq. 27 (warp_sphdem/solvers/isph.py)")
    surface_tension: float = F(0.0728, lo=0.0, hi=10.0, unit="N/m")
    supply: Supply = field(default_factory=Supply)


@dataclass
class Coupling:
    """SPH-DEM interaction (paper eq. 3-10, 20-21)."""
    ergun_alpha: float = F(150.0, lo=0.0, hi=1e4, doc="alpha_c of eq. 5")
    ergun_beta: float = F(1.75, lo=0.0, hi=1e3, doc="beta_c of eq. 6")
    porosity_min: float = F(0.2, lo=0.01, hi=0.99, doc="lower clamp of porosity")
    wen_yu_switch: float = F(0.8, lo=0.0, hi=1.0, doc="porosity above which Wen-Yu replaces Ergun")


@dataclass
class TimeControl:
    end: float = F(1.0, lo=0.0, hi=1e6, unit="s")
    output_interval: float = F(0.01, lo=0.0, hi=1e6, lo_open=True, unit="s")
    dt: float = F(0.0, lo=0.0, hi=10.0, unit="s", doc="fixed time step; 0 picks it from the stability rules")
    auto_dt: bool = F(True, doc="reduce a too-large dt with a warning instead of refusing it")
    dem_steps_per_contact: float = F(20.0, lo=1.0, hi=1e4, doc="N in dt = t_c / N")
    cfl: float = F(0.2, lo=1e-4, hi=1.0, doc="SPH CFL number")
    viscous_number: float = F(0.125, lo=1e-4, hi=1.0, doc="SPH viscous limit dt <= c h^2 / nu")
    max_velocity: float = F(0.0, lo=0.0, hi=1e5, unit="m/s",
                            doc="expected top speed for the CFL rule; 0 estimates it from gravity and height")
    dem_substeps: int = F(0, lo=0, hi=10000, doc="DEM sub-steps per SPH step; 0 derives it from the contact time")
    guard_interval: int = F(50, lo=1, hi=1000000, doc="steps between device-side divergence checks")
    speed_limit: float = F(0.0, lo=0.0, hi=1e6, unit="m/s", doc="divergence bound on particle speed; 0: automatic")
    checkpoint_interval: float = F(0.0, lo=0.0, hi=1e6, unit="s",
                                   doc="simulated time between periodic checkpoints (checkpoint.h5, replaced each "
                                       "time); 0: none during the run. The final one is time.final_checkpoint's")
    final_checkpoint: bool = F(True, doc="write checkpoint.h5 at the end of the run, so that `warp-sphdem run "
                                         "--resume RUN --end-time T` extends it to T; false leaves it out "
                                         "(a run with periodic checkpoints, or a resumed one, still ends "
                                         "with one: its checkpoint then matches its last frame)")
    last_good: bool = F(True, doc="keep a device copy of the state after each passed divergence check, saved "
                                  "as last_good.h5 if the run stops with exit 3; it costs the bytes of the "
                                  "state (summary.json last_good_bytes, 0.4-0.7 kB a grain with contacts); "
                                  "false frees them for a larger scene, and a stopped run then saves none")
    stop_on_warning: bool = F(False, doc="stop the run (exit 3, last state in last_good.h5) at the first output "
                                         "frame where a run warning holds (a PPE solve that ended above "
                                         "water.ppe_tolerance, a neighbour list at >= 90 % of "
                                         "soil.contact_capacity or water.neighbor_capacity, or a "
                                         "water.ppe_tolerance below 1e-6, the float32 floor); false: the run "
                                         "goes on and lists them in summary.json's `warnings`")
    cuda_graph: bool = F(True, doc="on CUDA, capture runs of steps as CUDA graphs and replay them")


@dataclass
class Region:
    """A region filled with particles of one phase."""
    phase: str = F("soil", choices=PHASES)
    shape: str = F("box", choices=("box", "cylinder", "sphere", "points"))
    lo: list[float] = F(default_factory=lambda: [0.0, 0.0, 0.0], length=3, lo=-1e6, hi=1e6, unit="m")
    hi: list[float] = F(default_factory=lambda: [0.0, 0.0, 0.0], length=3, lo=-1e6, hi=1e6, unit="m")
    center: list[float] = F(default_factory=lambda: [0.0, 0.0, 0.0], length=3, lo=-1e6, hi=1e6, unit="m")
    radius: float = F(0.0, lo=0.0, hi=1e6, unit="m", doc="cylinder / sphere radius")
    height: float = F(0.0, lo=0.0, hi=1e6, unit="m", doc="cylinder height (axis z, base at center)")
    points: list[list[float]] = F(default_factory=list, lo=-1e6, hi=1e6, unit="m", doc="explicit positions")
    spacing: float = F(0.0, lo=0.0, hi=10.0, unit="m", doc="lattice spacing; 0 takes the phase's d")
    packing: str = F("cubic", choices=("cubic", "hcp", "random"))
    jitter: float = F(0.0, lo=0.0, hi=0.5, doc="random offset as a fraction of the spacing")
    velocity: list[float] = F(default_factory=lambda: [0.0, 0.0, 0.0], length=3, lo=-1e5, hi=1e5, unit="m/s")
    saturation: float = F(0.0, lo=0.0, hi=1.0, doc="initial saturation of soil in this region (scales cohesion)")
    fixed: bool = F(False, doc="particles are held in place (e.g. a packed bed)")
    porosity: float = F(1.0, lo=0.05, hi=1.0, doc="water regions: porosity of the soil they fill; particles are "
                                                  "placed at spacing d / porosity^(1/3) (each stands for the bulk "
                                                  "volume m / (porosity rho_f))")

    def validate(self, src, prefix):
        if self.porosity < 1.0 and self.phase != "water":
            raise SceneError(f"{src}: {prefix}.porosity: only water regions take a porosity < 1; allowed: 1 for soil")
        if self.shape == "box":
            for a in range(3):
                if not self.hi[a] > self.lo[a]:
                    raise SceneError(f"{src}: {prefix}.hi[{a}]: must exceed {prefix}.lo[{a}] = {self.lo[a]:g} m")
        elif self.shape in ("cylinder", "sphere"):
            if self.radius <= 0.0:
                raise SceneError(f"{src}: {prefix}.radius: must be > 0 m for a {self.shape}")
            if self.shape == "cylinder" and self.height <= 0.0:
                raise SceneError(f"{src}: {prefix}.height: must be > 0 m for a cylinder")
        elif self.shape == "points":
            for i, p in enumerate(self.points):
                if len(p) != 3:
                    raise SceneError(f"{src}: {prefix}.points[{i}]: expected 3 coordinates, got {len(p)}")


@dataclass
class Output:
    fields: list[str] = F(default_factory=lambda: ["position", "velocity", "radius", "id"],
                          choices=("position", "velocity", "radius", "id", "omega", "pressure", "porosity",
                                   "saturation", "density", "free_surface"))
    usd: bool = F(False, doc="also write scene.usdc frame by frame")


@dataclass
class Scene:
    scene: SceneInfo = field(default_factory=SceneInfo)
    modules: Modules = field(default_factory=Modules)
    domain: Domain = field(default_factory=Domain)
    soil: Soil = field(default_factory=Soil)
    water: Water = field(default_factory=Water)
    coupling: Coupling = field(default_factory=Coupling)
    time: TimeControl = field(default_factory=TimeControl)
    regions: list[Region] = field(default_factory=list)
    output: Output = field(default_factory=Output)
    preset: str = F("", doc="resolution preset applied (set by the loader)")

    def validate(self, src, prefix):
        for i, r in enumerate(self.regions):
            if r.phase == "water" and not self.modules.sph:
                raise SceneError(f"{src}: regions[{i}].phase: 'water' needs modules.sph = true")
        su, dom = self.water.supply, self.domain
        if su.enabled:
            if not self.modules.sph:
                raise SceneError(f"{src}: water.supply.{'walls' if su.walls else 'region'}: needs modules.sph = true")
            if su.close_outlet and dom.outlet.shape != "rect":
                raise SceneError(f"{src}: water.supply.close_outlet: needs a floor outlet (domain.outlet.shape = "
                                 f"'rect'); allowed: false")
            height = dom.hi[2] - dom.lo[2]
            if su.level > height:
                raise SceneError(f"{src}: water.supply.level: allowed (0, {height:g}] m (the domain's height)")
            for w in su.walls:
                a = "xyz".index(w[0])
                if w not in dom.walls:
                    raise SceneError(f"{src}: water.supply.walls: '{w}' is not a solid wall; allowed: "
                                     f"{[v for v in dom.walls if v[0] != 'z']}")
                if 2.0 * su.width >= dom.hi[a] - dom.lo[a]:
                    raise SceneError(f"{src}: water.supply.width: allowed [0, {0.5 * (dom.hi[a] - dom.lo[a]):g}) m "
                                     f"(half the domain along {w[0]})")

    def phase_spacing(self, phase: str) -> float:
        return self.soil.diameter if phase == "soil" else self.water.spacing
