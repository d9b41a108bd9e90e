/*
 * A C flight executive in miniature: links libaeronav_fsw.a, steps the core through a scripted
 * fault and checks the mode sequence. Run by tests/capi.rs (`cargo test`); exits non-zero and says
 * what it saw on any mismatch.
 *
 * Script: boot -> Nominal; LiDAR anomaly -> SafeHold; clean for K + dwell -> Nominal; ground
 * INHIBIT -> Passive (held while clean); RESUME -> SafeHold -> Nominal; a long anomaly ->
 * SafeHold -> MpcFallback (escalation) -> Nominal; a NaN policy action -> SafeHold -> Nominal.
 */
#include <math.h>
#include <stddef.h>
#include <stdio.h>
#include <string.h>

#include "aeronav_fsw.h"

static int failures = 0;

#define CHECK(cond, ...)                                  \
    do {                                                  \
        if (!(cond)) {                                    \
            failures++;                                   \
            printf("CHECK FAILED (%s:%d) %s: ", __FILE__, \
                   __LINE__, #cond);                      \
            printf(__VA_ARGS__);                          \
            printf("\n");                                 \
        }                                                 \
    } while (0)

/* Simulated flight clock: each reading advances by `charge_us`; the first one also tries to call
 * back into the core, which must answer BUSY. */
typedef struct {
    uint64_t now_us;
    uint64_t charge_us;
    int reentry_tried;
    int32_t reentry_status;
} SimClock;

static uint64_t sim_now(void *ctx) {
    SimClock *c = (SimClock *)ctx;
    if (!c->reentry_tried) {
        c->reentry_tried = 1;
        c->reentry_status = aeronav_fsw_mode();
    }
    c->now_us += c->charge_us;
    return c->now_us;
}

static const char *mode_name(int m) {
    switch (m) {
    case AERONAV_MODE_BOOT: return "Boot";
    case AERONAV_MODE_NOMINAL: return "Nominal";
    case AERONAV_MODE_SAFE_HOLD: return "SafeHold";
    case AERONAV_MODE_MPC_FALLBACK: return "MpcFallback";
    case AERONAV_MODE_PASSIVE: return "Passive";
    default: return "?";
    }
}

typedef struct {
    const char *name;
    uint32_t cycles;
    float overall;     /* detector score, overall */
    float lidar;       /* detector score, LiDAR channel */
    uint8_t opcode;    /* ground command on the phase's first cycle */
    float policy_x;    /* policy's force x (NaN: a broken inference output) */
    uint64_t charge_us; /* clock charge per reading on the phase's first cycle */
} Phase;

static const uint8_t EXPECTED[] = {
    AERONAV_MODE_BOOT,     AERONAV_MODE_NOMINAL,      AERONAV_MODE_SAFE_HOLD, AERONAV_MODE_NOMINAL,
    AERONAV_MODE_PASSIVE,  AERONAV_MODE_SAFE_HOLD,    AERONAV_MODE_NOMINAL,   AERONAV_MODE_SAFE_HOLD,
    AERONAV_MODE_MPC_FALLBACK, AERONAV_MODE_NOMINAL,  AERONAV_MODE_SAFE_HOLD, AERONAV_MODE_NOMINAL,
};
#define N_EXPECTED (sizeof EXPECTED / sizeof EXPECTED[0])
#define MAX_SEEN 64

int main(void) {
    AeronavCycleInputs in;
    AeronavCycleOutputs out;
    AeronavTelemetryFrame tm;
    AeronavEventRecord ev;
    AeronavFswConfig cfg;
    SimClock clock = {0, 10, 0, 0};

    printf("abi sizes: CycleInputs=%zu CycleOutputs=%zu TelemetryFrame=%zu "
           "scores_fresh@%zu ground@%zu\n",
           sizeof(AeronavCycleInputs), sizeof(AeronavCycleOutputs), sizeof(AeronavTelemetryFrame),
           offsetof(AeronavCycleInputs, scores_fresh), offsetof(AeronavCycleInputs, ground));

    /* The library is the ABI this program was compiled against (callable before init). */
    CHECK(aeronav_fsw_abi_version() == AERONAV_FSW_ABI_VERSION, "abi version");

    /* Error paths: before init, null pointers, a bad config. */
    memset(&in, 0, sizeof in);
    CHECK(aeronav_fsw_mode() == AERONAV_STATUS_NOT_INITIALIZED, "mode before init");
    CHECK(aeronav_fsw_step(&in, &out) == AERONAV_STATUS_NOT_INITIALIZED, "step before init");
    CHECK(aeronav_fsw_default_config(NULL) == AERONAV_STATUS_NULL_POINTER, "null config out");
    CHECK(aeronav_fsw_default_config(&cfg) == AERONAV_STATUS_OK, "default config");
    cfg.n = 3;
    cfg.m = 5;
    cfg.k_clear = 10;
    cfg.boot_cycles = 12; /* >= K: the latch has seen K clean samples when Boot ends */
    cfg.min_dwell_cycles = 10;
    cfg.escalate_after_cycles = 30;
    cfg.mpc_lockout_cycles = 100;
    {
        AeronavFswConfig bad = cfg;
        bad.sigma = -1.0f;
        CHECK(aeronav_fsw_init(&bad, sim_now, &clock) == AERONAV_STATUS_BAD_CONFIG, "bad sigma");
        CHECK(aeronav_fsw_mode() == AERONAV_STATUS_NOT_INITIALIZED, "bad config initialized");
    }
    CHECK(aeronav_fsw_init(NULL, sim_now, &clock) == AERONAV_STATUS_NULL_POINTER, "null cfg");
    CHECK(aeronav_fsw_init(&cfg, sim_now, &clock) == AERONAV_STATUS_OK, "init");
    CHECK(aeronav_fsw_step(NULL, &out) == AERONAV_STATUS_NULL_POINTER, "null inputs");
    CHECK(aeronav_fsw_step(&in, NULL) == AERONAV_STATUS_NULL_POINTER, "null outputs");
    CHECK(aeronav_fsw_telemetry(&tm) == AERONAV_STATUS_NO_TELEMETRY, "telemetry before a step");
    printf("config: tau=%.2f N=%u M=%u K=%u boot=%u dwell=%u escalate=%u\n",
           cfg.mu + cfg.k * cfg.sigma, cfg.n, cfg.m, cfg.k_clear, cfg.boot_cycles,
           cfg.min_dwell_cycles, cfg.escalate_after_cycles);

    const float nan = nanf("");
    const Phase script[] = {
        {"boot", 20, 0.5f, 0.1f, AERONAV_OPCODE_NONE, 0.4f, 10},
        {"lidar fault", 6, 6.0f, 8.0f, AERONAV_OPCODE_NONE, 0.4f, 10},
        {"recover", 30, 0.5f, 0.1f, AERONAV_OPCODE_NONE, 0.4f, 10},
        {"inhibit", 1, 0.5f, 0.1f, AERONAV_OPCODE_INHIBIT, 0.4f, 10},
        {"passive", 15, 0.5f, 0.1f, AERONAV_OPCODE_NONE, 0.4f, 10},
        {"resume", 1, 0.5f, 0.1f, AERONAV_OPCODE_RESUME, 0.4f, 10},
        /* The first cycle here overruns the perception and GNC budgets (30 ms > 20 and 25 ms
         * between each group's two clock readings; both run every frame, perception first). */
        {"settle", 20, 0.5f, 0.1f, AERONAV_OPCODE_NONE, 0.4f, 30000},
        {"long fault", 60, 6.0f, 8.0f, AERONAV_OPCODE_NONE, 0.4f, 10},
        {"recover 2", 30, 0.5f, 0.1f, AERONAV_OPCODE_NONE, 0.4f, 10},
        {"nan policy", 3, 0.5f, 0.1f, AERONAV_OPCODE_NONE, nan, 10},
        {"recover 3", 20, 0.5f, 0.1f, AERONAV_OPCODE_NONE, 0.4f, 10},
    };

    uint8_t seen[MAX_SEEN];
    size_t n_seen = 0;
    seen[n_seen++] = (uint8_t)aeronav_fsw_mode();
    unsigned events = 0, mode_events = 0, latches = 0, clears = 0, slip_events = 0, rejects = 0;
    uint32_t cycle = 0;

    for (size_t p = 0; p < sizeof script / sizeof script[0]; p++) {
        const Phase *ph = &script[p];
        for (uint32_t i = 0; i < ph->cycles; i++, cycle++) {
            memset(&in, 0, sizeof in);
            in.time_us = (uint64_t)cycle * 50000u;
            in.scores_fresh = true;
            in.scores.overall = ph->overall;
            in.scores.channel[AERONAV_CHANNEL_LIDAR] = ph->lidar;
            in.scores.channel[AERONAV_CHANNEL_RGBD] = 0.1f;
            in.scores.channel[AERONAV_CHANNEL_IMU] = 0.1f;
            in.scores.channel[AERONAV_CHANNEL_RADIATION] = 0.1f;
            in.controllers.policy_status = AERONAV_INFERENCE_STATUS_OK;
            in.controllers.policy.force[0] = ph->policy_x;
            in.controllers.policy.torque[2] = 3.0f; /* out of range: the guard clamps it */
            in.controllers.safe.torque[0] = -0.2f;
            in.controllers.mpc.force[1] = 0.3f;
            in.controllers.mpc_status = AERONAV_MPC_STATUS_SOLVED;
            in.nav.valid = true;
            in.nav.att_q_ib[0] = 1.0f;
            in.ground.opcode = i == 0 ? ph->opcode : AERONAV_OPCODE_NONE;
            clock.charge_us = i == 0 ? ph->charge_us : 10;

            AeronavStatus st = aeronav_fsw_step(&in, &out);
            CHECK(st == AERONAV_STATUS_OK, "step %u returned %d", cycle, (int)st);
            CHECK(out.cycle == cycle, "cycle %u reported %u", cycle, out.cycle);
            CHECK(aeronav_fsw_mode() == out.mode, "mode() %d vs out.mode %u", aeronav_fsw_mode(),
                  out.mode);
            const float *f = out.command.force, *t = out.command.torque;
            for (int k = 0; k < 3; k++) {
                CHECK(isfinite(f[k]) && fabsf(f[k]) <= 1.0f, "cycle %u force[%d]=%f", cycle, k, f[k]);
                CHECK(isfinite(t[k]) && fabsf(t[k]) <= 1.0f, "cycle %u torque[%d]=%f", cycle, k, t[k]);
            }
            if (out.mode == AERONAV_MODE_BOOT || out.mode == AERONAV_MODE_PASSIVE) {
                CHECK(out.source == AERONAV_COMMAND_SOURCE_ZERO && f[0] == 0.0f && t[2] == 0.0f,
                      "cycle %u: thrust in %s", cycle, mode_name(out.mode));
            }
            if (out.mode == AERONAV_MODE_NOMINAL) {
                CHECK(!out.fault_latched, "cycle %u: Nominal while latched", cycle);
                CHECK(out.source == AERONAV_COMMAND_SOURCE_POLICY && t[2] == 1.0f,
                      "cycle %u: Nominal flies the clamped policy", cycle);
            }
            if (out.mode_changed) {
                CHECK(n_seen < MAX_SEEN, "too many transitions");
                if (n_seen < MAX_SEEN) seen[n_seen++] = out.mode;
            }

            unsigned changes_this_cycle = 0;
            while ((st = aeronav_fsw_pop_event(&ev)) == AERONAV_STATUS_OK) {
                events++;
                CHECK(ev.cycle == cycle, "event %u stamped %u in cycle %u", ev.id, ev.cycle, cycle);
                switch (ev.id) {
                case AERONAV_EVENT_ID_MODE_CHANGED:
                    mode_events++;
                    changes_this_cycle++;
                    CHECK(ev.arg[1] == out.mode, "event to-mode %u vs %u", ev.arg[1], out.mode);
                    printf("transition cycle=%u %s -> %s trigger=%u phase=%s\n", ev.cycle,
                           mode_name((int)ev.arg[0]), mode_name((int)ev.arg[1]), ev.arg[2], ph->name);
                    break;
                case AERONAV_EVENT_ID_FAULT_LATCHED:
                    latches++;
                    CHECK(ev.arg[1] == AERONAV_CHANNEL_LIDAR, "latch attributed to %u", ev.arg[1]);
                    CHECK(ev.value == 6.0f, "latch score %f", ev.value);
                    printf("latched cycle=%u onset=%u channel=%u\n", ev.cycle, ev.arg[0], ev.arg[1]);
                    break;
                case AERONAV_EVENT_ID_FAULT_CLEARED:
                    clears++;
                    printf("cleared cycle=%u after=%u\n", ev.cycle, ev.arg[0]);
                    break;
                case AERONAV_EVENT_ID_CYCLE_SLIP:
                    slip_events++;
                    printf("slip cycle=%u group=%u exec_us=%u budget_us=%u\n", ev.cycle, ev.arg[0],
                           ev.arg[1], ev.arg[2]);
                    break;
                case AERONAV_EVENT_ID_INPUT_REJECTED:
                    rejects++;
                    break;
                default:
                    break;
                }
            }
            CHECK(st == AERONAV_STATUS_NO_EVENT, "drain ended with %d", (int)st);
            CHECK(changes_this_cycle == (out.mode_changed ? 1u : 0u), "cycle %u: %u mode events",
                  cycle, changes_this_cycle);
        }
    }

    printf("mode timeline:");
    for (size_t i = 0; i < n_seen; i++) printf("%s%s", i ? " -> " : " ", mode_name(seen[i]));
    printf("\n");
    int match = n_seen == N_EXPECTED && memcmp(seen, EXPECTED, N_EXPECTED) == 0;
    CHECK(match, "mode sequence differs from the script's expectation (%zu modes seen, %zu expected)",
          n_seen, (size_t)N_EXPECTED);

    CHECK(clock.reentry_tried && clock.reentry_status == AERONAV_STATUS_BUSY,
          "re-entry from the clock returned %d", clock.reentry_status);
    CHECK(latches == 2 && clears == 2, "latches %u clears %u", latches, clears);
    CHECK(slip_events == 2, "slip events %u", slip_events);
    CHECK(rejects >= 1, "NaN policy not reported");

    CHECK(aeronav_fsw_telemetry(&tm) == AERONAV_STATUS_OK, "telemetry");
    CHECK(tm.cycle == cycle - 1, "telemetry cycle %u", tm.cycle);
    CHECK(tm.mode == AERONAV_MODE_NOMINAL && !tm.fault_latched, "final mode %u", tm.mode);
    CHECK(tm.fault_latch_cycle != AERONAV_NO_CYCLE && tm.fault_clear_cycle > tm.fault_latch_cycle,
          "latch %u clear %u", tm.fault_latch_cycle, tm.fault_clear_cycle);
    CHECK(tm.slips[AERONAV_GROUP_ID_GNC] == 1, "gnc slips %u", tm.slips[AERONAV_GROUP_ID_GNC]);
    CHECK(tm.slips[AERONAV_GROUP_ID_PERCEPTION] == 1, "perception slips %u",
          tm.slips[AERONAV_GROUP_ID_PERCEPTION]);
    CHECK(tm.max_exec_us[AERONAV_GROUP_ID_GNC] == 30000, "gnc max exec %u",
          tm.max_exec_us[AERONAV_GROUP_ID_GNC]);
    CHECK(tm.events_total == events && tm.events_dropped == 0, "events total %u seen %u dropped %u",
          tm.events_total, events, tm.events_dropped);
    printf("telemetry: cycle=%u mode=%s tau=%.2f latch=%u clear=%u onset=%u slips_gnc=%u "
           "max_exec_gnc_us=%u rejected=%u sanitized=%u events=%u\n",
           tm.cycle, mode_name(tm.mode), tm.tau, tm.fault_latch_cycle, tm.fault_clear_cycle,
           tm.fault_onset_cycle, tm.slips[0], tm.max_exec_us[0], tm.inputs_rejected,
           tm.commands_sanitized, tm.events_total);
    printf("events drained: %u (mode changes %u)\n", events, mode_events);

    if (failures) {
        printf("FAIL: %d check(s) failed\n", failures);
        return 1;
    }
    printf("PASS\n");
    return 0;
}
