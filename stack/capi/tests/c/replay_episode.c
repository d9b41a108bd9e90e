/*
 * SIL-080: a flight executive in C flies the assembled flight software over recorded sensor frames.
 *
 *   replay_episode FRAMES METHOD WEIGHTS_DIR OUT
 *
 * FRAMES is the little-endian record stack_capi/tests/c_episode.rs writes (one SIL episode of the
 * plant); every frame goes through aeronav_stack_step at its 50 ms tick, and each guarded command
 * (6 float32) and mode byte is appended to OUT for the Rust test to compare with the Rust
 * executive's. The ABI's error paths are exercised first. Prints the mode timeline and PASS.
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "aeronav_stack.h"

static const uint8_t *cur;
static const uint8_t *end;

static void need(size_t n) {
  if ((size_t)(end - cur) < n) {
    fprintf(stderr, "frames file truncated\n");
    exit(2);
  }
}
static uint8_t u8(void) { need(1); return *cur++; }
static uint32_t u32(void) {
  uint32_t v; need(4); memcpy(&v, cur, 4); cur += 4; return v; /* little-endian host */
}
static uint64_t u64(void) {
  uint64_t v; need(8); memcpy(&v, cur, 8); cur += 8; return v;
}
static float f32(void) { float v; need(4); memcpy(&v, cur, 4); cur += 4; return v; }
static void f32s(float *dst, size_t n) { for (size_t i = 0; i < n; i++) dst[i] = f32(); }

static const char *mode_name(uint8_t m) {
  switch (m) {
    case AERONAV_MODE_BOOT: return "Boot";
    case AERONAV_MODE_NOMINAL: return "Nominal";
    case AERONAV_MODE_SAFE_HOLD: return "SafeHold";
    case AERONAV_MODE_MPC_FALLBACK: return "MpcFallback";
    case AERONAV_MODE_PASSIVE: return "Passive";
    default: return "?";
  }
}

#define EXPECT(cond, ...)                                   \
  do {                                                      \
    if (!(cond)) {                                          \
      fprintf(stderr, "FAIL %s:%d: ", __FILE__, __LINE__);  \
      fprintf(stderr, __VA_ARGS__);                         \
      fprintf(stderr, " (last error: %s)\n", aeronav_stack_last_error()); \
      return 1;                                             \
    }                                                       \
  } while (0)

int main(int argc, char **argv) {
  if (argc != 5) {
    fprintf(stderr, "usage: %s FRAMES METHOD WEIGHTS_DIR OUT\n", argv[0]);
    return 2;
  }
  FILE *in = fopen(argv[1], "rb");
  if (!in) { perror(argv[1]); return 2; }
  fseek(in, 0, SEEK_END);
  long size = ftell(in);
  fseek(in, 0, SEEK_SET);
  uint8_t *data = malloc((size_t)size);
  if (!data || fread(data, 1, (size_t)size, in) != (size_t)size) { fprintf(stderr, "read failed\n"); return 2; }
  fclose(in);
  cur = data;
  end = data + size;
  need(4);
  if (memcmp(cur, "ANSF", 4) != 0) { fprintf(stderr, "not a frames file\n"); return 2; }
  cur += 4;
  if (u32() != 1) { fprintf(stderr, "frames version\n"); return 2; }
  uint32_t frames = u32(), width = u32(), height = u32();
  AeronavStackConfig cfg = {0};
  cfg.version = AERONAV_STACK_CONFIG_VERSION;
  f32s(cfg.initial_att_q_ib, 4);
  cfg.method = argv[2];
  cfg.weights_dir = argv[3];
  cfg.preset = "train";

  /* Error paths: typed codes and a message, never a crash. */
  AeronavStack *h = NULL;
  EXPECT(aeronav_stack_init(NULL, &h) == AERONAV_STACK_STATUS_NULL_POINTER, "null config");
  AeronavStackConfig bad = cfg;
  bad.version = 99;
  EXPECT(aeronav_stack_init(&bad, &h) == AERONAV_STACK_STATUS_BAD_CONFIG, "bad version");
  EXPECT(strstr(aeronav_stack_last_error(), "version") != NULL, "message names the version");
  bad = cfg;
  bad.method = "no-such-method";
  EXPECT(aeronav_stack_init(&bad, &h) == AERONAV_STACK_STATUS_UNKNOWN_METHOD, "unknown method");
  bad = cfg;
  bad.method = "ta-ppo";
  bad.weights_dir = "/nonexistent";
  EXPECT(aeronav_stack_init(&bad, &h) == AERONAV_STACK_STATUS_UNAVAILABLE, "missing weights");
  EXPECT(strstr(aeronav_stack_last_error(), "aeronav train") != NULL, "message names the command");
  bad = cfg;
  bad.flags = 0x80u;
  EXPECT(aeronav_stack_init(&bad, &h) == AERONAV_STACK_STATUS_BAD_CONFIG, "unknown flag bit");
  EXPECT(strstr(aeronav_stack_last_error(), "flags") != NULL, "message names the flags");
  bad = cfg;
  bad.preset = "huge";
  EXPECT(aeronav_stack_init(&bad, &h) == AERONAV_STACK_STATUS_BAD_CONFIG, "bad preset");

  EXPECT(aeronav_stack_init(&cfg, &h) == AERONAV_STACK_STATUS_OK, "init %s", argv[2]);

  /* The flight core's own ABI is in this library too: a program that needs both links this one
     staticlib (two Rust staticlibs in one program collide on the Rust runtime's symbols). */
  EXPECT(aeronav_fsw_abi_version() == AERONAV_FSW_ABI_VERSION, "fsw ABI version");
  AeronavFswConfig fsw_cfg;
  EXPECT(aeronav_fsw_default_config(&fsw_cfg) == AERONAV_STATUS_OK, "fsw default config");
  EXPECT(aeronav_fsw_init(&fsw_cfg, NULL, NULL) == AERONAV_STATUS_OK, "fsw init");
  AeronavCycleInputs fsw_in;
  memset(&fsw_in, 0, sizeof fsw_in);
  AeronavCycleOutputs fsw_out;
  EXPECT(aeronav_fsw_step(&fsw_in, &fsw_out) == AERONAV_STATUS_OK, "fsw step");
  AeronavTelemetryFrame tm;
  EXPECT(aeronav_stack_telemetry(h, &tm) == AERONAV_STACK_STATUS_NO_TELEMETRY, "telemetry before step");

  FILE *out = fopen(argv[4], "wb");
  if (!out) { perror(argv[4]); return 2; }
  size_t max_points = 0;
  float *points = NULL;
  float *pixels = malloc(sizeof(float) * 4u * width * height);
  if (!pixels) return 2;
  uint8_t last_mode = 255;
  printf("mode timeline:");
  for (uint32_t i = 0; i < frames; i++) {
    uint64_t time_us = u64();
    AeronavStackFrame f;
    memset(&f, 0, sizeof f);
    f.sensors.stamp_us = u64();
    f.sensors.seq = u32();
    f32s(f.sensors.imu.gyro_radps, 3);
    f32s(f.sensors.imu.accel_mps2, 3);
    f32s(f.sensors.imu.mag_ref_body, 3);
    f.sensors.imu.valid = u8();
    f.sensors.beacon.range_m = f32();
    f.sensors.beacon.azimuth_rad = f32();
    f.sensors.beacon.elevation_rad = f32();
    f.sensors.beacon.fresh = u8();
    f.sensors.radiation.dose_rate_ugy_s = f32();
    f.sensors.radiation.valid = u8();
    f.sensors.lidar_returns = u32();
    f.sensors.camera_valid = u8();
    f.lidar_fresh = u8();
    f.lidar_valid = u8();
    f.lidar_stamp_us = u64();
    f.lidar_point_count = u32();
    if (f.lidar_point_count > max_points) {
      max_points = f.lidar_point_count;
      points = realloc(points, sizeof(float) * 3u * max_points);
      if (!points) return 2;
    }
    f32s(points, 3u * f.lidar_point_count);
    f.lidar_points = points;
    f.camera_fresh = u8();
    f.camera_valid = u8();
    f.camera_stamp_us = u64();
    f.camera_width = width;
    f.camera_height = height;
    if (f.camera_fresh && f.camera_valid) f32s(pixels, 4u * width * height);
    f.camera_pixels = pixels;

    AeronavStackOutput o;
    if (i == 1) {
      /* A tick out of sequence is refused and changes nothing. */
      EXPECT(aeronav_stack_step(h, &f, time_us + 1, &o) == AERONAV_STACK_STATUS_BAD_TIME, "bad time");
      EXPECT(aeronav_stack_step(h, NULL, time_us, &o) == AERONAV_STACK_STATUS_NULL_POINTER, "null frame");
    }
    EXPECT(aeronav_stack_step(h, &f, time_us, &o) == AERONAV_STACK_STATUS_OK, "step %u", i);
    fwrite(o.command.force, sizeof(float), 3, out);
    fwrite(o.command.torque, sizeof(float), 3, out);
    fwrite(&o.mode, 1, 1, out);
    if (o.mode != last_mode) {
      printf(" %s", mode_name(o.mode));
      last_mode = o.mode;
    }
  }
  printf("\n");
  EXPECT(cur == end, "trailing bytes in the frames file");
  EXPECT(aeronav_stack_telemetry(h, &tm) == AERONAV_STACK_STATUS_OK, "telemetry");
  printf("cycles %u\n", frames);
  fclose(out);
  aeronav_stack_free(h);
  free(points);
  free(pixels);
  free(data);
  printf("PASS\n");
  return 0;
}
