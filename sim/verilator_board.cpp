// The Verilated board wrapper as a shared library, stepped from Python (sim/native_board.py).
//
// Python schedules input changes at exact picosecond times (the IMU line, the button, pc_rx)
// and calls board_run(until): the clock is generated here and the model runs every step before
// `until`, or stops after the step in which imu_tx changed (the IMU model must see that edge
// before it runs on). pc_tx is decoded here by an ideal 8N1 receiver (the same rules as
// sim.uart_line.LineReceiver without oversampling: start at the falling edge, each bit sampled
// at its centre), so Python receives whole bytes with their times, never line edges; the
// `status` port is watched and every change is logged with its time (frame accounting).
//
// Time-step semantics are those of the cocotb backends: inputs scheduled at time t are applied
// before the clock edge at t is evaluated; Amaranth's sync logic is posedge only, so a falling
// edge costs no evaluation (only Verilator's record of the clock's last value is reset).
//
// Idle stretches are skipped exactly. The model's whole state is its root object (the build
// checks that Verilator made no other module class). After a few rising edges with no input
// change, consecutive post-edge states A, B, C are compared:
//  * A == B: the state is a fixed point of the clock; every cycle before the next scheduled
//    input change (or `until`) would reproduce it.
//  * otherwise, if every byte outside the relay's phase accumulators (its UARTs' bit clocks:
//    NCO_MEMBERS in board_nco.h, `acc` and its sum `total`) is the same in A, B and C, and each
//    accumulator either stays or grows by its increment at both steps, then, by the
//    accumulators' construction (gateware/uart.py _NCO: they reach the rest of the design only
//    through the carry out, registered as `tick`), every following cycle repeats that step
//    until an accumulator comes within two increments of its carry.
// The cycles so found are counted, not evaluated (the accumulators advanced arithmetically);
// the edges from there on run as usual. Between IMU frames the relay is at a fixed point, and
// within a character only the bit clocks move between bit ticks: most cycles are skipped.
#include <algorithm>
#include <cstdint>
#include <bit>
#include <ctime>
#include <cstring>
#include <queue>
#include <vector>

#include "Vboard_fast.h"
#include "Vboard_fast___024root.h"
#include "verilated.h"
#include "board_ports.h"    // generated per build: the wrapper's ports (PORT_LIST, STATUS_WORDS)
#ifdef BOARD_SKIP_IDLE
#include "board_nco.h"      // generated per build: the phase accumulators (NCO_MEMBERS)
#endif

#ifdef BOARD_DIRECT_EVAL
// eval_step() also takes two mutexes per call (deleter, thread message queue), about a third of
// the time of this small design; the single-threaded board needs neither. The build defines
// BOARD_DIRECT_EVAL only when this Verilator generates the function under this name.
void Vboard_fast___024root___eval(Vboard_fast___024root* vlSelf);
#endif

typedef unsigned __int128 u128;

// A falling edge needs no evaluation, only Verilator's record of the clock's last value reset
// (its edge detector compares with it). That record is a generated member: when this Verilator
// names it differently, every falling edge is evaluated instead.
template <typename Root>
static inline bool forget_clock_high(Root* root) {
    if constexpr (requires { root->__Vtrigprevexpr___TOP__clk__0 = 0; }) {
        root->__Vtrigprevexpr___TOP__clk__0 = 0;
        return true;
    } else {
        return false;
    }
}

namespace {

struct Event {
    uint64_t t;
    uint64_t seq;
    int pin;
    uint64_t value;
    bool operator>(const Event& o) const { return t != o.t ? t > o.t : seq > o.seq; }
};

struct RxByte {
    uint64_t t_start, t_done;   // ps; t_done rounded down (the stop-bit sample)
    uint8_t value, framing_error;
};

// sim.uart_line.LineReceiver(baud, oversample=None), exact: times are compared in units of
// 1 / (2 * baud numerator) ps, so every sample point (start + (2k + 1) half bits) is an integer.
struct LineRx {
    u128 two_bn = 1, half_bit = 1;
    std::vector<uint64_t> times;
    std::vector<uint8_t> levels;
    uint8_t initial = 1, level = 1;
    uint64_t hunt = 0;
    bool strict = false;
    uint64_t glitches = 0;
    std::vector<RxByte> out;
    size_t taken = 0;

    void configure(uint64_t bn, uint64_t bd) {
        two_bn = (u128)2 * bn;
        half_bit = (u128)1000000000000ULL * bd;
    }
    void feed(uint64_t t, uint8_t lv) {
        if (lv != level) {
            times.push_back(t);
            levels.push_back(lv);
            level = lv;
        }
    }
    uint8_t level_at(u128 s) const {   // s in scaled units
        uint64_t lim = (uint64_t)(s / two_bn);   // edges at t <= s  <=>  t <= floor(s)
        size_t i = std::upper_bound(times.begin(), times.end(), lim) - times.begin();
        return i == 0 ? initial : levels[i - 1];
    }
    long next_fall() const {
        size_t j = strict ? std::upper_bound(times.begin(), times.end(), hunt) - times.begin()
                          : std::lower_bound(times.begin(), times.end(), hunt) - times.begin();
        for (; j < times.size(); j++)
            if (levels[j] == 0) return (long)j;
        return -1;
    }
    void decode(uint64_t until) {       // every character whose stop sample is <= until
        u128 lim = (u128)until * two_bn;
        for (;;) {
            long j = next_fall();
            if (j < 0) break;
            uint64_t ts = times[j];
            u128 base = (u128)ts * two_bn;
            u128 done = base + 19 * half_bit;
            if (done > lim) break;
            if (level_at(base + half_bit) != 0) {        // too short to be a start bit
                glitches++;
                hunt = ts;
                strict = true;
                continue;
            }
            uint8_t v = 0;
            for (int i = 0; i < 8; i++)
                v |= level_at(base + (2 * (i + 1) + 1) * half_bit) << i;
            uint8_t fe = level_at(done) == 0;
            uint64_t done_ps = (uint64_t)(done / two_bn);
            out.push_back(RxByte{ts, done_ps, v, fe});
            hunt = done_ps;          // edges strictly after the stop sample: t > floor(done)
            strict = true;
        }
        prune();
    }
    void prune() {
        size_t i = std::upper_bound(times.begin(), times.end(), hunt) - times.begin();
        if (i > 1025) {
            i -= 1;
            initial = levels[i - 1];
            times.erase(times.begin(), times.begin() + i);
            levels.erase(levels.begin(), levels.begin() + i);
        }
    }
};

struct StatusEntry {
    uint64_t t;
    uint32_t w[STATUS_WORDS > 0 ? STATUS_WORDS : 1];
};

struct Board {
    VerilatedContext ctx;
    Vboard_fast* top;
    uint64_t half, now = 0, next_edge, seq = 0;
    bool clk = false;
    std::priority_queue<Event, std::vector<Event>, std::greater<Event>> q;
    uint8_t pc_prev = 1, imu_prev = 1;
    LineRx pc;
    std::vector<std::pair<uint64_t, uint8_t>> imu_edges;
    std::vector<StatusEntry> status_log;
    uint32_t status_prev[STATUS_WORDS > 0 ? STATUS_WORDS : 1] = {0};
    uint64_t evals = 0, skipped = 0;
#ifdef BOARD_SKIP_IDLE
    static_assert(std::endian::native == std::endian::little);
    static constexpr size_t STATE_BYTES = sizeof(Vboard_fast___024root);
    static constexpr unsigned WAIT_MIN = 4, WAIT_MAX = 1024;   // quiet edges before a check
    struct Counter {
        size_t off, size;
        uint64_t limit, inc;      // the carry comes at `limit` (2^width of the accumulator)
    };
    std::vector<Counter> counters;
    std::vector<std::pair<size_t, size_t>> rest;   // [begin, end) bytes outside the counters
    alignas(64) unsigned char snap_a[STATE_BYTES], snap_b[STATE_BYTES];
    int phase = 0;                // 0: counting quiet edges; 1: A taken; 2: A and B taken
    bool skip_enabled = true;
    unsigned quiet = 0, wait = WAIT_MIN;           // doubles after each failed check
    uint64_t until_ = 0;
#endif

    explicit Board(uint64_t half_ps) : half(half_ps), next_edge(half_ps) {
        top = new Vboard_fast(&ctx, "");
        top->clk = 0;
        top->eval();                              // initial values, settle
        pc_prev = top->pc_tx;
        imu_prev = top->imu_tx;
        read_status(status_prev);
#ifdef BOARD_SKIP_IDLE
        auto* base = reinterpret_cast<unsigned char*>(top->rootp);
#define BOARD_NCO(member, width, increment)                                                   \
        counters.push_back(Counter{                                                           \
            (size_t)(reinterpret_cast<unsigned char*>(&top->rootp->member) - base),           \
            sizeof(top->rootp->member), 1ULL << (width), (increment)});
        NCO_MEMBERS(BOARD_NCO)
#undef BOARD_NCO
        std::sort(counters.begin(), counters.end(),
                  [](const Counter& x, const Counter& y) { return x.off < y.off; });
        size_t at = 0;
        for (const Counter& c : counters) {
            if (c.off > at) rest.push_back({at, c.off});
            at = c.off + c.size;
        }
        if (at < STATE_BYTES) rest.push_back({at, STATE_BYTES});
#endif
    }
    ~Board() {
        top->final();
        delete top;
    }
    void read_status(uint32_t* w) {
#if STATUS_WORDS > 0
        STATUS_READ(top, w);
#else
        (void)w;
#endif
    }
    inline void eval() {
        evals++;
#ifdef BOARD_DIRECT_EVAL
        Vboard_fast___024root___eval(top->rootp);
#else
        top->eval();
#endif
    }
#ifdef BOARD_SKIP_IDLE
    static uint64_t load(const unsigned char* p, size_t n) {
        uint64_t v = 0;
        std::memcpy(&v, p, n);
        return v;
    }
    bool rest_equal(const unsigned char* x, const unsigned char* y) const {
        for (auto [b, e] : rest)
            if (std::memcmp(x + b, y + b, e - b) != 0) return false;
        return true;
    }
    // Whole cycles the model may skip after post-edge states A, B, C (C: the root now): 0 if
    // none, UINT64_MAX if no accumulator moves.
    uint64_t skippable(const unsigned char* a, const unsigned char* b,
                       const unsigned char* c) const {
        if (!rest_equal(a, b) || !rest_equal(b, c)) return 0;
        uint64_t k = ~0ULL;
        for (const Counter& n : counters) {
            uint64_t va = load(a + n.off, n.size), vb = load(b + n.off, n.size),
                     vc = load(c + n.off, n.size);
            uint64_t d = vb - va;
            if (vc - vb != d || (d != 0 && d != n.inc)) return 0;
            if (d == 0) continue;
            if (vc >= n.limit) return 0;
            uint64_t steps = (n.limit - 1 - vc) / d;   // increments that stay below the carry
            if (steps <= 2) return 0;
            k = std::min(k, steps - 2);
        }
        return k;
    }
    // Count, without evaluating, min(k, every whole cycle (falling then rising edge) before
    // the next input change or `until`); the accumulators advance by their step (C - B) per
    // cycle, the rest of the state stays.
    void skip(uint64_t k, const unsigned char* b, const unsigned char* c) {
        uint64_t t_end = q.empty() ? until_ : std::min(until_, q.top().t);
        uint64_t period = 2 * half;           // next_edge is the coming falling edge
        if (t_end <= next_edge + half) return;
        uint64_t m = std::min(k, (t_end - next_edge - half - 1) / period + 1);
        auto* base = reinterpret_cast<unsigned char*>(top->rootp);
        for (const Counter& n : counters) {
            uint64_t vc = load(c + n.off, n.size), v = vc + m * (vc - load(b + n.off, n.size));
            std::memcpy(base + n.off, &v, n.size);
        }
        next_edge += m * period;
        evals += m;
        skipped += m;
    }
    void checked(bool found) {
        phase = 0;
        quiet = 0;
        wait = found ? WAIT_MIN : std::min(2 * wait, WAIT_MAX);
    }
    // after a rising edge with no input change
    void quiet_edge() {
        const auto* state = reinterpret_cast<const unsigned char*>(top->rootp);
        if (phase == 0) {
            if (++quiet >= wait) {
                std::memcpy(snap_a, state, STATE_BYTES);
                phase = 1;
            }
        } else if (phase == 1) {
            if (std::memcmp(snap_a, state, STATE_BYTES) == 0) {      // a fixed point
                checked(true);
                skip(~0ULL, state, state);
            } else {
                std::memcpy(snap_b, state, STATE_BYTES);
                phase = 2;
            }
        } else {
            uint64_t k = skippable(snap_a, snap_b, state);
            checked(k > 0);
            if (k > 0) skip(k, snap_b, state);
        }
    }
#endif
    // 1: stopped after the step at `now` in which imu_tx changed; 0: every step before `until`.
    int run(uint64_t until, int stop_on_imu_tx) {
        const uint64_t NEVER = ~0ULL;
#ifdef BOARD_SKIP_IDLE
        until_ = until;
#endif
        for (;;) {
            uint64_t te = q.empty() ? NEVER : q.top().t;
            uint64_t t = std::min(next_edge, te);
            if (t >= until) {
                now = until;
                return 0;
            }
            now = t;
            bool changed = false;
            while (!q.empty() && q.top().t == t) {
                const Event& e = q.top();
                port_set(top, e.pin, e.value);
                q.pop();
                changed = true;
            }
            bool rise = false;
            if (t == next_edge) {
                clk = !clk;
                next_edge += half;
                top->clk = clk;
                if (clk || !forget_clock_high(top->rootp)) rise = true;
            }
            if (!(rise || changed)) continue;
            eval();
            uint8_t p = top->pc_tx;
            if (p != pc_prev) {
                pc_prev = p;
                pc.feed(t, p);
            }
#if STATUS_WORDS > 0
            uint32_t w[STATUS_WORDS];
            read_status(w);
            if (std::memcmp(w, status_prev, sizeof w) != 0) {
                StatusEntry s;
                s.t = t;
                std::memcpy(s.w, w, sizeof w);
                status_log.push_back(s);
                std::memcpy(status_prev, w, sizeof w);
            }
#endif
            uint8_t m = top->imu_tx;
            if (m != imu_prev) {
                imu_prev = m;
                imu_edges.push_back({t, m});
                if (stop_on_imu_tx) {
#ifdef BOARD_SKIP_IDLE
                    phase = 0;        // the next check starts afresh after Python's turn
                    quiet = 0;
#endif
                    return 1;
                }
            }
#ifdef BOARD_SKIP_IDLE
            if (skip_enabled) {
                if (rise && clk && !changed) {
                    quiet_edge();
                } else {
                    phase = 0;
                    quiet = 0;
                }
            }
#endif
        }
    }
};

}  // namespace

extern "C" {

void* board_new(uint64_t half_ps) { return new Board(half_ps); }
void board_free(void* h) { delete static_cast<Board*>(h); }
int board_port_count() { return PORT_COUNT; }
const char* board_port_name(int i) { return (i >= 0 && i < PORT_COUNT) ? PORT_NAMES[i] : nullptr; }
int board_status_words() { return STATUS_WORDS; }

int board_schedule(void* h, int pin, uint64_t t_ps, uint64_t value) {
    Board* b = static_cast<Board*>(h);
    if (t_ps < b->now || pin < 0 || pin >= PORT_COUNT) return -1;
    b->q.push(Event{t_ps, b->seq++, pin, value});
    return 0;
}
int board_schedule_many(void* h, int pin, size_t n, const uint64_t* t, const uint8_t* v) {
    Board* b = static_cast<Board*>(h);
    if (pin < 0 || pin >= PORT_COUNT) return -1;
    for (size_t i = 0; i < n; i++) {
        if (t[i] < b->now) return -1;
        b->q.push(Event{t[i], b->seq++, pin, v[i]});
    }
    return 0;
}
static uint64_t thread_cpu_ns() {
    timespec ts;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return (uint64_t)ts.tv_sec * 1000000000ULL + ts.tv_nsec;
}
static uint64_t run_cpu_ns = 0;       // CPU time spent in board_run (the profile's C++ share)

int board_run(void* h, uint64_t until_ps, int stop_on_imu_tx) {
    uint64_t t0 = thread_cpu_ns();
    int r = static_cast<Board*>(h)->run(until_ps, stop_on_imu_tx);
    run_cpu_ns += thread_cpu_ns() - t0;
    return r;
}
uint64_t board_run_cpu_ns() { return run_cpu_ns; }
uint64_t board_now(void* h) { return static_cast<Board*>(h)->now; }
uint64_t board_evals(void* h) { return static_cast<Board*>(h)->evals; }
// rising edges counted in board_evals without being evaluated (idle skips)
uint64_t board_skipped(void* h) { return static_cast<Board*>(h)->skipped; }
// 1 when this build can skip idle stretches; `enable` 0 evaluates every cycle (the reference
// the skip is tested against)
int board_skip_idle(void* h, int enable) {
#ifdef BOARD_SKIP_IDLE
    static_cast<Board*>(h)->skip_enabled = enable != 0;
    return 1;
#else
    (void)h, (void)enable;
    return 0;
#endif
}
uint64_t board_get(void* h, int pin) { return port_get(static_cast<Board*>(h)->top, pin); }

void board_pc_baud(void* h, uint64_t num, uint64_t den) { static_cast<Board*>(h)->pc.configure(num, den); }
// Decode pc_tx up to `until_ps`; copy out the bytes not taken before (at most `max`).
size_t board_pc_take(void* h, uint64_t until_ps, uint64_t* t_start, uint64_t* t_done,
                     uint8_t* value, uint8_t* fe, size_t max) {
    LineRx& rx = static_cast<Board*>(h)->pc;
    rx.decode(until_ps);
    size_t n = 0;
    while (rx.taken < rx.out.size() && n < max) {
        const RxByte& r = rx.out[rx.taken++];
        t_start[n] = r.t_start;
        t_done[n] = r.t_done;
        value[n] = r.value;
        fe[n] = r.framing_error;
        n++;
    }
    if (rx.taken == rx.out.size()) {
        rx.out.clear();
        rx.taken = 0;
    }
    return n;
}
uint64_t board_pc_glitches(void* h) { return static_cast<Board*>(h)->pc.glitches; }

size_t board_imu_tx_take(void* h, uint64_t* t, uint8_t* level, size_t max) {
    auto& e = static_cast<Board*>(h)->imu_edges;
    size_t n = std::min(max, e.size());
    for (size_t i = 0; i < n; i++) {
        t[i] = e[i].first;
        level[i] = e[i].second;
    }
    e.erase(e.begin(), e.begin() + n);
    return n;
}
int board_status_read(void* h, uint32_t* words) {
    Board* b = static_cast<Board*>(h);
    b->read_status(words);
    return STATUS_WORDS;
}
// Status changes since the last call: times and STATUS_WORDS words each.
size_t board_status_take(void* h, uint64_t* t, uint32_t* words, size_t max) {
    auto& log = static_cast<Board*>(h)->status_log;
    size_t n = std::min(max, log.size());
    for (size_t i = 0; i < n; i++) {
        t[i] = log[i].t;
        std::memcpy(words + i * (STATUS_WORDS > 0 ? STATUS_WORDS : 1), log[i].w,
                    sizeof(uint32_t) * (STATUS_WORDS > 0 ? STATUS_WORDS : 1));
    }
    log.erase(log.begin(), log.begin() + n);
    return n;
}

}  // extern "C"
