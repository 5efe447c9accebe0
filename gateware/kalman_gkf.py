"""The "gkf" datapath program: the host's default tilt filter (host.attitude, method "gkf") in
fixed point, in the op language of gateware.kalman_program.

Per sample, as host.attitude._gkf's kernel (docs/kalman.md, "The gkf program"):
  levelling on the first sample (q from the accelerometer, shortest rotation);
  predict q <- q * exp((w - b) dt / 2) (third-order sin/cos), renormalised (one Newton step);
  P <- F P F^T + Q with F = [[I2, G], [0, I3]], G = -dt R[0:2, :];
  the accelerometer in the level frame, 2nd-order Butterworth low-passed there (DF-II
  transposed, states initialised at steady state and rotated with every correction),
  normalised, measures the two tilt errors in two sequential scalar updates whose noise grows
  with | |a|/g - 1 | (acceleration rejection); the correction is injected into q and b.
  Output: pitch and roll of the gravity estimate (third row of R), the x/y gyro biases.
Differences from the host kernel (the float transcription sim.gkf_reference has the same
ones, and bench.kalman_gkf measures what they cost against the host's filter): no rest
detection (so no bias measurement at rest and no delayed gyro buffer); the correction
rotates q and the low-pass states to first order in the (small) tilt correction; dt is the
counter step over the rate; the parameters are fixed per rate at build time: program "gkf"
with the host's GKF_PARAMS (what host.attitude.GkfTilt(rate) runs: the streaming default,
suited to MEMS units such as BROAD's), program "gkf-atomic" with host.attitude.noise's figures
for the Atomic IMU at 1.5 g (drifting analog gyros: the accelerometer trusted within 0.1 s).

Formats (LSB): quaternion, rotation matrix, level-frame acceleration 2^-30; the low-pass's
output and states 2^-32 (LF); body accelerations 2^-19 g; rates and biases 2^-30 rad/s; tilt
errors and half-angle increments 2^-32 rad; covariance 2^-39 (PF; rad, rad/s mixed), its bias
block 2^-37..2^-46 (bias_block_frac); r and s 2^-37 (RF); gains 2^-30; G 2^-38 s; low-pass
coefficients 2^-32; CORDIC inputs 2^-19 (accelerations) / 2^-22 (gravity).
"""
import math

from protocol import BODY_ACC, BODY_GYRO, RATES_HZ
from protocol.attitude import program_status
from protocol.calibration import REG

from .kalman_program import (CORDIC_GAIN, DT_MANT, Abs, Cal, Const, Conv, CordicOut, CordicStart,
                             CordicWait, DEGEN, DivOut, DivStart, DivWait, DtShift, Mac, Out,
                             Output, Program, RateConst, Reg, Scale, Step, UnlessDegen, _cal_reset)

__all__ = ["gkf_program", "GKF", "GKF_ATOMIC", "GKF_MEMS_PARAMS", "GKF_ATOMIC_PARAMS",
           "GKF_PROGRAM_PARAMS", "GKF_TILT0", "GKF_BIAS0", "GKF_ACC_MAG_GAIN", "butterworth",
           "bias_block_frac"]

# gateware may not import host: tests/gateware/test_kalman_gkf.py holds both tables to it.
# host.attitude.GKF_PARAMS (the host's default, every rate)
GKF_MEMS_PARAMS = {hz: dict(gyro_noise=1e-3, bias_walk=5e-5, acc_noise=1.8e-3, acc_tau=3.0)
                   for hz in RATES_HZ}
# host.attitude.noise.gkf_params_from_noise(atomic_imu_noise(rate, 1.5)) per protocol.RATES_HZ
GKF_ATOMIC_PARAMS = {
    100: dict(gyro_noise=0.0013286, bias_walk=0.00528888, acc_noise=0.000273446, acc_tau=0.103841),
    200: dict(gyro_noise=0.00128224, bias_walk=0.00528888, acc_noise=0.00026079, acc_tau=0.10157),
    250: dict(gyro_noise=0.00127276, bias_walk=0.00528888, acc_noise=0.000258184, acc_tau=0.101093),
    300: dict(gyro_noise=0.00126641, bias_walk=0.00528888, acc_noise=0.000256432, acc_tau=0.10077),
}
GKF_TILT0, GKF_BIAS0, GKF_ACC_MAG_GAIN = 0.1, 0.01, 5.0     # host GKF_PARAMS

QF, AF, WF, TF, PF, KF, GF, CF, OF = 30, 19, 30, 32, 39, 30, 38, 32, 22
# the measurement noise r and the innovation variance s = P_jj + r: coarser than P, so that r
# (up to (1 + gain | |a|/g - 1 |)^2 acc_noise^2 rate) saturates no earlier than before
RF = 37
# the low-pass's output and states: ~1e-9 of rounding per op at 2^-30 g reaches the output
# amplified by 1 / (1 + a1 + a2) ~ 4e5 (poles near 1: tau 3 s at 300 Hz), ~0.02 deg of tilt
# at rest; each bit more halves it. 2^-32: +-4 g per level-frame axis of the low-passed
# acceleration (tau 3 s with gkf; 0.1 s with gkf-atomic, where a 50 ms 6 g shock peaks near
# 3.4 g); beyond, the states saturate and STATUS_SATURATED is set.
LF = 32
QX = 12                         # extra fraction bits of the process-noise accumulators
BX_MAX = 7                      # extra fraction bits of the bias block of P, at most
BIAS_HORIZON_S = 3600.0         # the bias block's format holds its growth this long unobserved
N_STATES = 5


def butterworth(tau, rate_hz):
    """(b0, b1, a1, a2) of the host's 2nd-order Butterworth low-pass (bilinear, VQF's cutoff)."""
    dt = 1.0 / rate_hz
    kk = math.tan(math.pi * math.sqrt(2.0) / (2.0 * math.pi * tau) * dt)
    nrm = 1.0 / (1.0 + math.sqrt(2.0) * kk + kk * kk)
    b0 = kk * kk * nrm
    return b0, 2 * b0, 2.0 * (kk * kk - 1.0) * nrm, (1.0 - math.sqrt(2.0) * kk + kk * kk) * nrm


def bias_block_frac(params, bias0=GKF_BIAS0):
    """The fraction bits of P's bias block (the rest of P is 2^-PF): from RF up to BX_MAX more
    than PF, the finest where bias0^2 plus BIAS_HORIZON_S of unobserved bias walk (the yaw
    bias at rest) fits a word. With the MEMS table the bias variances settle near 1e4 LSB at
    2^-37, the balance of ~1 LSB of process noise and ~1 LSB of update per frame: rounded
    there the balance, and the tilt with it, drifts (0.44 deg RMS on BROAD trial 07 in float
    with only that rounding; 2^-42: 0.002 deg)."""
    walk = max(p["bias_walk"] for p in params.values()) ** 2
    top = bias0 ** 2 + walk * BIAS_HORIZON_S
    return max((f for f in range(RF, PF + BX_MAX + 1) if top * 2 ** f < 2 ** 34),
               default=RF)


def _pname(i, k):
    i, k = min(i, k), max(i, k)
    return f"p{i}{k}"


def _fold_shifts(reset, sample):
    """Fewer product shifts (a smaller product-window multiplexer): an op with a constant
    factor takes the next shift that an op of two registers needs anyway, its constant scaled
    by the difference. rnd(a * c * 2^j, s + j) == rnd(a * c, s): results are bit-identical."""
    def walk(ops):
        for op in ops:
            if isinstance(op, UnlessDegen):
                yield from walk(op.ops)
            elif isinstance(op, Mac):
                yield op

    def const(x):
        return isinstance(x, (Const, RateConst))

    fixed = {0}
    for op in walk(reset + sample):
        if isinstance(op.shift, DtShift):
            fixed |= {op.shift.base, op.shift.base + 1}
        elif not (const(op.a) or const(op.b)):
            fixed.add(op.shift)
    lim = 1 << 34

    def scale(x, j):
        if isinstance(x, Const):
            return Const(x.value << j) if abs(x.value << j) < lim else None
        vals = tuple(v << j for v in x.values)
        return RateConst(vals) if all(abs(v) < lim for v in vals) else None

    def fold(op):
        if isinstance(op, UnlessDegen):
            return UnlessDegen(tuple(fold(o) for o in op.ops))
        if not isinstance(op, Mac) or isinstance(op.shift, DtShift) or op.shift in fixed:
            return op
        for s in sorted(x for x in fixed if x > op.shift):
            for field in ("b", "a"):
                x = getattr(op, field)
                y = scale(x, s - op.shift) if const(x) else None
                if y is not None:
                    return Mac(op.dst, y if field == "a" else op.a, y if field == "b" else op.b,
                               op.c, s, op.width, op.sub, op.zero_if_degen)
        return op
    return tuple(fold(o) for o in reset), tuple(fold(o) for o in sample)


def gkf_program(params=None, name="gkf", tilt0=GKF_TILT0, bias0=GKF_BIAS0,
                acc_mag_gain=GKF_ACC_MAG_GAIN):
    """The gkf program with `params` (per rate: gyro_noise, bias_walk, acc_noise, acc_tau;
    default GKF_MEMS_PARAMS); `name` one of protocol.attitude.PROGRAMS (its status bits)."""
    params = GKF_MEMS_PARAMS if params is None else params
    bf = bias_block_frac(params, bias0)
    pf = lambda i, k: bf if min(i, k) >= 2 else PF    # noqa: E731 (an entry's fraction bits)
    R, one, zero = Reg, Const(1), Const(0)
    per_rate = lambda f: RateConst(tuple(f(params[hz], hz) for hz in RATES_HZ))  # noqa: E731
    bw = {hz: butterworth(params[hz]["acc_tau"], hz) for hz in RATES_HZ}
    fb0, fb1, fa1, fa2 = (RateConst(tuple(round(bw[hz][j] * 2 ** CF) for hz in RATES_HZ))
                          for j in range(4))
    init_s1 = RateConst(tuple(round((1 - bw[hz][0]) * 2 ** CF) for hz in RATES_HZ))
    init_s2 = RateConst(tuple(round((bw[hz][0] - bw[hz][3]) * 2 ** CF) for hz in RATES_HZ))
    # process noise per frame period with QX extra fraction bits: P (2^-37) cannot hold a
    # bias_walk^2 dt of ~1 LSB, so its increments are sigma-delta accumulated (below)
    qg = per_rate(lambda p, hz: round(p["gyro_noise"] ** 2 / hz * 2 ** (PF + QX)))
    qb = per_rate(lambda p, hz: round(p["bias_walk"] ** 2 / hz * 2 ** (bf + QX)))
    r_min = {hz: params[hz]["acc_noise"] ** 2 * hz * 2 ** RF for hz in RATES_HZ}
    r0 = per_rate(lambda p, hz: round(r_min[hz]))
    # the gains' divisor: 2^NK <= every R, so NK / S < 1 fits the divider's quotient
    nk = math.floor(math.log2(min(r_min.values())))
    kc = round(CORDIC_GAIN * 2 ** 32)
    k2c = round(CORDIC_GAIN ** 2 * 2 ** 31)
    inv_k2 = round(2 ** 31 / CORDIC_GAIN ** 2)
    k2thr = round(CORDIC_GAIN ** 2 * 2 ** 15)
    dtm = RateConst(DT_MANT)
    q = ["qw", "qx", "qy", "qz"]

    def mac(dst, a, b, c=zero, sh=0, w=35, sub=False):
        return Mac(R(dst) if isinstance(dst, str) else dst, R(a) if isinstance(a, str) else a,
                   R(b) if isinstance(b, str) else b, R(c) if isinstance(c, str) else c, sh, w, sub)

    def normalise(src, dst):
        """dst = src * (3 - |src|^2) / 2: one Newton step towards unit norm (|src| ~ 1)."""
        ops = [mac("nq", src[0], src[0], zero, QF)]
        ops += [mac("nq", s, s, "nq", QF) for s in src[1:]]
        ops.append(mac("nf", "nq", one, Const(3 << (QF - 1)), 1, sub=True))
        ops += [mac(d, s, "nf", zero, QF) for s, d in zip(src, dst)]
        return ops

    def hamilton(a, b, dst, sh):
        """dst = a (x) b for quaternions of register names (w, x, y, z)."""
        (aw, ax, ay, az), (bw_, bx, by, bz) = a, b
        terms = ((+1, aw, bw_), (-1, ax, bx), (-1, ay, by), (-1, az, bz),
                 (+1, aw, bx), (+1, ax, bw_), (+1, ay, bz), (-1, az, by),
                 (+1, aw, by), (-1, ax, bz), (+1, ay, bw_), (+1, az, bx),
                 (+1, aw, bz), (+1, ax, by), (-1, ay, bx), (+1, az, bw_))
        ops = []
        for n, (sg, u, v) in enumerate(terms):
            d = dst[n // 4]
            ops.append(mac(d, u, v, zero if n % 4 == 0 else d, sh, sub=sg < 0))
        return ops

    # --- front: dt, accelerations (2^-19 g), rates (2^-30 turn/s -> rad/s) ------------------
    gyro_regs = ((REG["gyro_offset_roll"], REG["gyro_scale_roll"]),
                 (REG["gyro_offset_pitch"], REG["gyro_scale_pitch"]),
                 (REG["gyro_offset_yaw"], REG["gyro_scale_yaw"]))
    acc = [mac(f"a{j}", Conv(ch, sg < 0, REG["acc_offset_ax"] + ch),
               Scale(REG["acc_scale_ax"] + ch, False), zero, 8, 24)
           for j, (ch, sg) in enumerate(BODY_ACC)]
    c2pi = round(2 * math.pi * 2 ** 30)
    rates = []
    for k, ((ch, sg), (off, sc)) in enumerate(zip(BODY_GYRO, gyro_regs)):
        rates += [mac(f"wt{k}", Conv(ch, sg < 0, off), Scale(sc, True), zero, 0, 35),
                  mac(f"nwb{k}", f"wt{k}", Const(c2pi), f"b{k}", 30, sub=True)]   # b - w
    front = [*acc, mac("dts", Step(), dtm),     # Step is readable from the 2nd slot after idle
             CordicStart(Abs(R("a2")), R("a0"), Abs(R("a0")), R("a1")),   # |(z, x)|, |(x, y)|
             *rates,
             mac("thr", Const(k2thr), Cal(REG["acc_min"]), zero, 8, 32),
             CordicWait(),
             mac("mzx", CordicOut(0, "mag"), one), mac("mxy", CordicOut(1, "mag"), one),
             mac("ka1", Const(kc), "a1", zero, 32),
             CordicStart(R("mzx"), R("ka1"), R("mzx"), R("ka1")),          # K^2 |a|
             CordicWait(),
             mac("ma", CordicOut(0, "mag"), one)]

    # --- levelling on the first sample with an accelerometer reading ----------------------
    # q ~ (|a| + az, ay, -ax, 0): the shortest rotation taking "up" to e_z
    level = [mac("lw", Const(k2c), "a2", "ma", 31), mac("lx", Const(k2c), "a1", zero, 31),
             mac("ly", Const(k2c), "a0", zero, 31, sub=True), mac("lk", Const(kc), "mxy", zero, 32),
             CordicStart(Abs(R("lw")), R("lk"), Abs(R("lw")), R("lk")),  # K |q'|
             *(mac(f"k{n}", Const(kc), n, zero, 32) for n in ("lw", "lx", "ly")),
             CordicWait(), mac("ln", CordicOut(0, "mag"), one)]
    # a quotient is read at shift 0 (the datapath applies its sign in the adder); each is
    # rescaled while the next division runs
    pend = []
    for n, d in (("klw", "qw"), ("klx", "qx"), ("kly", "qy")):
        level += [DivStart(R(n), R("ln")), *pend, DivWait(), mac(f"{d}q", DivOut(), one)]
        pend = [mac(d, f"{d}q", one, zero, 34 - QF)]
    level += pend
    level += [mac("qz", zero, zero), mac("started", one, one)]
    # one branch: skipped unless |a| >= acc_min (|a| - acc_min < 2^27 LSB) and not started
    start = [mac("dm", "thr", one, "ma", 0, sub=True),
             mac(DEGEN, "started", Const(-(1 << 30)), "dm"),
             UnlessDegen(tuple(level))]

    # --- predict -----------------------------------------------------------------------------
    half = [mac(f"h{k}", "dts", f"nwb{k}", zero, DtShift(WF + 23 + 1 - TF), sub=True)
            for k in range(3)]                                # (w - b) dt / 2, 2^-32 rad
    half += [mac("hn", "h0", "h0", zero, TF), mac("hn", "h1", "h1", "hn", TF),
             mac("hn", "h2", "h2", "hn", TF),
             mac("dw", "hn", one, Const(1 << QF), TF - QF + 1, sub=True),        # cos
             mac("sf", "hn", Const(round(2 ** 32 / 6)), Const(1 << QF), TF - QF + 32, sub=True)]
    half += [mac(f"d{k}", f"h{k}", "sf", zero, TF) for k in range(3)]           # sin / |h| * h
    predict_q = [*half, *hamilton(q, ["dw", "d0", "d1", "d2"], ["tw", "tx", "ty", "tz"], QF),
                 *normalise(["tw", "tx", "ty", "tz"], q)]
    rot = []
    qw, qx, qy, qz = q
    for rname, diag, terms in (("r00", True, (("qy", "qy"), ("qz", "qz"))),
                              ("r01", False, ((+1, "qx", "qy"), (-1, "qw", "qz"))),
                              ("r02", False, ((+1, "qx", "qz"), (+1, "qw", "qy"))),
                              ("r10", False, ((+1, "qx", "qy"), (+1, "qw", "qz"))),
                              ("r11", True, (("qx", "qx"), ("qz", "qz"))),
                              ("r12", False, ((+1, "qy", "qz"), (-1, "qw", "qx"))),
                              ("r20", False, ((+1, "qx", "qz"), (-1, "qw", "qy"))),
                              ("r21", False, ((+1, "qy", "qz"), (+1, "qw", "qx"))),
                              ("r22", True, (("qx", "qx"), ("qy", "qy")))):
        if diag:
            (u0, v0), (u1, v1) = terms
            rot += [mac(rname, u0, v0, Const(1 << QF), QF - 1, sub=True),
                    mac(rname, u1, v1, rname, QF - 1, sub=True)]
        else:
            (s0, u0, v0), (s1, u1, v1) = terms
            rot += [mac(rname, u0, v0, zero, QF - 1, sub=s0 < 0),
                    mac(rname, u1, v1, rname, QF - 1, sub=s1 < 0)]
    G = [[f"g{i}{k}" for k in range(3)] for i in range(2)]
    cov = [mac(G[i][k], "dts", f"r{i}{k}", zero, DtShift(23 + QF - GF), sub=True)
           for i in range(2) for k in range(3)]
    for i in range(2):                          # H = G C (C: the bias block)
        for k in range(3):
            cov += [mac(f"hc{i}{k}", G[i][l], _pname(2 + l, 2 + k), zero if l == 0 else f"hc{i}{k}",
                        GF + bf - PF) for l in range(3)]
    for i in range(2):
        for k in range(3):                      # E = B + H / 2, B += H
            cov += [mac(f"e{i}{k}", f"hc{i}{k}", one, _pname(i, 2 + k), 1),
                    mac(_pname(i, 2 + k), f"hc{i}{k}", one, _pname(i, 2 + k), 0)]
    for i, j in ((0, 0), (1, 1), (0, 1)):       # A += G E^T + E G^T
        if i == j:
            cov += [mac(_pname(i, i), G[i][k], f"e{i}{k}", _pname(i, i), GF - 1) for k in range(3)]
        else:
            cov += [mac("p01", G[0][k], f"e1{k}", "p01", GF) for k in range(3)]
            cov += [mac("p01", G[1][k], f"e0{k}", "p01", GF) for k in range(3)]
    for acc_, q_, diag in (("qga", qg, (0, 1)), ("qba", qb, (2, 3, 4))):
        # acc += Step q; inc = rnd(acc, QX); acc -= inc 2^QX: the increments average q exactly
        cov += [mac(acc_, Step(), q_, acc_), mac(f"{acc_}i", acc_, one, zero, QX),
                mac(acc_, f"{acc_}i", Const(1 << QX), acc_, 0, sub=True),
                *(mac(_pname(k, k), f"{acc_}i", one, _pname(k, k)) for k in diag)]

    # --- accelerometer update ------------------------------------------------------------------
    meas = []
    for i in range(3):                          # level-frame acceleration, 2^-30 g
        meas += [mac(f"m{i}", f"r{i}{k}", f"a{k}", zero if k == 0 else f"m{i}", AF)
                 for k in range(3)]
    msh = CF + QF - LF                          # m (2^-30) x coefficient -> 2^-LF
    lp_init = [*(op for i in range(3) for op in (mac(f"s1{i}", f"m{i}", init_s1, zero, msh),
                                                   mac(f"s2{i}", f"m{i}", init_s2, zero, msh))),
               mac("lpi", one, one)]
    meas += [mac(DEGEN, "lpi", Const(-1)), UnlessDegen(tuple(lp_init))]
    for i in range(3):                          # Butterworth, DF-II transposed
        meas += [mac(f"y{i}", f"m{i}", fb0, f"s1{i}", msh),
                 mac(f"s1{i}", f"m{i}", fb1, f"s2{i}", msh),
                 mac(f"s1{i}", f"y{i}", fa1, f"s1{i}", CF, sub=True),
                 mac(f"s2{i}", f"m{i}", fb0, zero, msh),
                 mac(f"s2{i}", f"y{i}", fa2, f"s2{i}", CF, sub=True),
                 mac(f"yc{i}", f"y{i}", one, zero, LF - AF, 24)]
    meas += [CordicStart(Abs(R("yc2")), R("yc0"), Abs(R("yc2")), R("yc0")),   # |(yz, yx)|
             mac("kyc1", Const(kc), "yc1", zero, 32),
             mac("kx", Const(k2c), "yc0", zero, 31), mac("ky", Const(k2c), "yc1", zero, 31),
             # acceleration rejection: sigma = acc_noise (1 + gain | |a|/g - 1 |)
             mac("an", "ma", Const(inv_k2), Const(-(1 << QF)), AF + 31 - QF),  # |a|/g - 1
             mac("ae", "an", Const(-1)), mac(DEGEN, "an", one),
             UnlessDegen((mac("ae", "an", one),)),
             mac("f1", "ae", Const(round(acc_mag_gain * 2 ** 10)), Const(1 << 24), QF + 10 - 24),
             mac("f2", "f1", "f1", zero, 34),                                   # 2^-14
             mac("r", r0, "f2", zero, 14),
             CordicWait(), mac("myn", CordicOut(0, "mag"), one),
             CordicStart(R("myn"), R("kyc1"), R("myn"), R("kyc1")),             # K^2 |y|
             CordicWait(), mac("yn", CordicOut(0, "mag"), one),
             DivStart(R("ky"), R("yn")), DivWait(), mac("nuq", DivOut(), one),
             DivStart(R("kx"), R("yn")), mac("nu", "nuq", one, zero, 34 - TF), DivWait(),
             mac("mxq", DivOut(), one)]         # mx = mxq / 4: in the second update

    def scalar_update(j, first):
        """x += K (innov - x_j), P -= K P_j. (first: x = 0 before; else innov = -mx - x_1.)"""
        ops = [mac("s", _pname(j, j), one, "r", PF - RF), DivStart(Const(1 << nk), R("s")),
               DivWait(), mac("inv", DivOut(), one)]
        ops += [mac(f"k{i}", _pname(i, j), "inv", zero, nk + 34 + PF - RF - KF)
                for i in range(N_STATES)]
        xf = [TF, TF, WF, WF, WF]
        if first:
            ops += [mac(f"x{i}", f"k{i}", "nu", zero, KF + TF - xf[i]) for i in range(N_STATES)]
        else:                                   # nnu = mx + x_1 = -(innovation)
            ops += [mac("nnu", "mxq", one, "x1", 34 - TF)]
            ops += [mac(f"x{i}", f"k{i}", "nnu", f"x{i}", KF + TF - xf[i], sub=True)
                    for i in range(N_STATES)]
        pairs = [(i, k) for i in range(N_STATES) for k in range(i, N_STATES)]
        rest = [(i, k) for i, k in pairs if j not in (i, k)]
        row = [(i, k) for i, k in pairs if j in (i, k)]
        ops += [mac(_pname(i, k), f"k{i}", _pname(j, k), _pname(i, k), KF + PF - pf(i, k), sub=True)
                for i, k in rest]
        ops += [mac(_pname(i, k), f"k{j}", _pname(i, k), _pname(i, k), KF, sub=True)
                for i, k in row]
        return ops

    # dq = (1, x0 / 2, x1 / 2, 0): written out, since its scalar part is exactly 1
    inject = [mac("tw", "x0", "qx", "qw", TF + 1, sub=True), mac("tw", "x1", "qy", "tw", TF + 1, sub=True),
              mac("tx", "x0", "qw", "qx", TF + 1), mac("tx", "x1", "qz", "tx", TF + 1),
              mac("ty", "x0", "qz", "qy", TF + 1, sub=True), mac("ty", "x1", "qw", "ty", TF + 1),
              mac("tz", "x0", "qy", "qz", TF + 1), mac("tz", "x1", "qx", "tz", TF + 1, sub=True),
              *normalise(["tw", "tx", "ty", "tz"], q)]
    for s in ("s1", "s2"):                      # the low-pass states rotate with the correction
        inject += [mac("vz", "x1", f"{s}0", f"{s}2", TF, sub=True),
                   mac("vz", "x0", f"{s}1", "vz", TF),
                   mac(f"{s}0", "x1", f"{s}2", f"{s}0", TF),
                   mac(f"{s}1", "x0", f"{s}2", f"{s}1", TF, sub=True),
                   mac(f"{s}2", "vz", one, zero)]
    inject += [mac(f"b{k}", f"x{2 + k}", one, f"b{k}") for k in range(3)]
    update = [*meas, *scalar_update(0, True), *scalar_update(1, False), *inject]

    # --- output: pitch and roll of the gravity estimate (third row of R), x/y biases ----------
    gsh = 2 * QF - OF - 1
    out = [mac("gx", "qx", "qz", zero, gsh), mac("gx", "qw", "qy", "gx", gsh, sub=True),
           mac("gy", "qy", "qz", zero, gsh), mac("gy", "qw", "qx", "gy", gsh),
           mac("gz", "qx", "qx", Const(1 << OF), gsh, sub=True),
           mac("gz", "qy", "qy", "gz", gsh, sub=True),
           CordicStart(Abs(R("gz")), R("gy"), Abs(R("gz")), R("gx")),
           mac("kgx", Const(-kc), "gx", zero, 32), mac("kgy", Const(kc), "gy", zero, 32),
           CordicWait(), mac("o1", CordicOut(0, "mag"), one), mac("o2", CordicOut(1, "mag"), one),
           CordicStart(R("o1"), R("kgx"), R("o2"), R("kgy")),
           # biases: 2^-30 rad/s -> 2^-16 turn/s (pitch: y, roll: x)
           mac(Out(2), "b1", Const(round(2 ** 24 / (2 * math.pi))), zero, 38, 16),
           mac(Out(3), "b0", Const(round(2 ** 24 / (2 * math.pi))), zero, 38, 16),
           mac(DEGEN, "thr", one, "ma", 0, sub=True),       # the status' degenerate flags
           CordicWait(),
           mac(Out(0), CordicOut(0, "ang"), one, zero, 16, 16),
           mac(Out(1), CordicOut(1, "ang"), one, zero, 16, 16),
           Output()]

    sample = (*front, *start, *predict_q, *rot, *cov,
              mac(DEGEN, "thr", one, "ma", 0, sub=True), UnlessDegen(tuple(update)), *out)
    p_init = [mac(_pname(i, k), Const(round((tilt0 if i < 2 else bias0) ** 2 * 2 ** pf(i, k))
                                      if i == k else 0), one)
              for i in range(N_STATES) for k in range(i, N_STATES)]
    reset = (*_cal_reset(), mac("qw", Const(1 << QF), one), *(mac(n, zero, zero) for n in
             ("qx", "qy", "qz", "b0", "b1", "b2", "started", "lpi", "qga", "qba")), *p_init)
    reset, sample = _fold_shifts(reset, sample)
    return Program(name, reset, sample, status=program_status(name))


GKF_PROGRAM_PARAMS = {"gkf": GKF_MEMS_PARAMS, "gkf-atomic": GKF_ATOMIC_PARAMS}
GKF = gkf_program(GKF_MEMS_PARAMS, "gkf")
GKF_ATOMIC = gkf_program(GKF_ATOMIC_PARAMS, "gkf-atomic")
