/* A fake MicronTracker libMTC.so for the tests of chordata_driver's mtc backend.
 *
 * Same C signatures as the calls the driver makes (MTC.h, 64-bit Linux: handles are intptr_t),
 * and as strict as the SDK about the order of calls, handles, pointers and enum ranges.
 * It plays back a path instead of looking through cameras:
 *   <calibration dir>/ must contain at least one *.calib file (else mtCannotOpenCalibrationFile),
 *   <calibration dir>/fake_path.txt  lines "t x_mm y_mm z_mm qx qy qz qw seen" (t: s since ResetMTTime;
 *                    q: the marker's true orientation in the camera frame, Hamilton, x y z w)
 *   <marker dir>/    every regular file is a marker template named like the file.
 * The SDK's conventions, as its users document them (not as chordata_driver assumes them):
 *   - Markers_TemplateItemGet counts from 1 (IGSTK fixed its loop to 1..Markers_TemplatesCount();
 *     index 0 is mtInvalidIndex), like Collection_Int;
 *   - Marker_NameGet writes the name's characters and their count, no terminating NUL (the users
 *     that pass a null length pointer and strlen() the buffer read stale characters);
 *   - Xform3D_RotQuaternionsGet of Marker2CameraXf gives the conjugate (inverse) of the rotation
 *     that takes marker coordinates to camera coordinates (IGSTK negates its vector part, the
 *     Air-Surgical driver inverts the transform before reading it, cisst/saw transposes the
 *     rotation matrix);
 *   - Camera_StreamingModeGet reads the mode the camera runs (default: FAKE_MTC_MODE="f,d,b",
 *     else 1,1,1); Cameras_StreamingModeSet takes the struct by value.
 * FAKE_MTC_TEMPLATE_BASE=0 plays an SDK that counts templates from 0 instead;
 * FAKE_MTC_MODE_STICKY=1: Cameras_StreamingModeSet says OK and changes nothing (an SDK whose enum
 * values mean something else);
 * FAKE_MTC_DRIFT_PPM=x makes the device clock run fast by x ppm (Camera_FrameMTTimeSecsGet).
 * When a line is "seen", every template is identified; template k (in name order) is reported
 * 100*k mm further along x, so a driver that takes the wrong marker is caught.
 * Cameras_GrabFrame blocks until the frame's time (like the camera), then the path loops.
 * FAKE_MTC_FAIL="Function@N" makes the N-th call of Function fail with mtInternalMTError.
 * Build: gcc -shared -fPIC -O1 -o libMTC.so fake_libmtc.c
 */
#define _GNU_SOURCE
#include <dirent.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

typedef intptr_t mtHandle;
typedef int mtCompletionCode;
enum { mtOK = 0, mtInvalidHandle = 1, mtInternalMTError = 3, mtNullPointer = 4, mtParameterOutOfRange = 6,
       mtOutBufferTooSmall = 8, mtCameraNotInitialized = 9, mtDataNotAvailable = 13,
       mtCannotAccessDirectory = 16, mtInvalidIndex = 18, mtCannotOpenCalibrationFile = 42,
       mtGrabFrameError = 56 };
typedef struct { int frame_type, decimation, bit_depth; } mtStreamingModeStruct;

#define MAXF 4096
#define MAXM 8
#define CAMERA ((mtHandle)0x1001)
#define SERIAL 23901514
#define MARKER0 ((mtHandle)0x2001)
#define COLL0 ((mtHandle)0x3001)
#define XF0 ((mtHandle)0x4001)
#define NH 64

static int attached, streaming, template_base = 1, grabbed, processed, n_frames, n_markers, frame_i = -1, loops;
static double T[MAXF], P[MAXF][7], period, drift_ppm;
static mtStreamingModeStruct mode_now;
static int SEEN[MAXF];
static char names[MAXM][256];
static int coll_used[NH], coll_count[NH];
static mtHandle coll_items[NH][MAXM];
static int xf_used[NH];
static double xf_shift[NH][3], xf_quat[NH][4];
static char last_error[512] = "no error";
static double epoch;
static char fail_fn[128];
static int fail_at, fail_calls;

static double mono(void) { struct timespec ts; clock_gettime(CLOCK_MONOTONIC, &ts); return ts.tv_sec + ts.tv_nsec * 1e-9; }
static int err(int code, const char *what) { snprintf(last_error, sizeof last_error, "%s", what); return code; }
static int injected(const char *fn) {
  if (fail_at && strcmp(fn, fail_fn) == 0 && ++fail_calls == fail_at) {
    snprintf(last_error, sizeof last_error, "fake: injected failure in %s", fn);
    return 1;
  }
  return 0;
}
#define INJECT(fn) if (injected(fn)) return mtInternalMTError

char *MTLastErrorString(void) { return last_error; }
void ResetMTTime(void) { epoch = mono(); }
double MTTimeSecs(void) { return mono() - epoch; }

static int ends_with(const char *s, const char *suf) {
  size_t n = strlen(s), m = strlen(suf);
  return n >= m && strcmp(s + n - m, suf) == 0;
}

static void reset_all(void) {
  attached = streaming = grabbed = processed = n_frames = n_markers = loops = 0;
  frame_i = -1;
  memset(coll_used, 0, sizeof coll_used);
  memset(xf_used, 0, sizeof xf_used);
}

mtCompletionCode Cameras_AttachAvailableCameras(char *dir) {
  reset_all();
  const char *f = getenv("FAKE_MTC_FAIL");
  fail_at = fail_calls = 0;
  const char *b = getenv("FAKE_MTC_TEMPLATE_BASE");
  template_base = (b && atoi(b) == 0) ? 0 : 1;
  const char *dr = getenv("FAKE_MTC_DRIFT_PPM");
  drift_ppm = dr ? atof(dr) : 0.0;
  const char *m = getenv("FAKE_MTC_MODE");
  mode_now.frame_type = mode_now.decimation = mode_now.bit_depth = 1;
  if (m) sscanf(m, "%d,%d,%d", &mode_now.frame_type, &mode_now.decimation, &mode_now.bit_depth);
  if (f && strchr(f, '@')) { snprintf(fail_fn, sizeof fail_fn, "%.*s", (int)(strchr(f, '@') - f), f); fail_at = atoi(strchr(f, '@') + 1); }
  INJECT("Cameras_AttachAvailableCameras");
  if (!dir) return err(mtNullPointer, "Cameras_AttachAvailableCameras: null directory");
  DIR *d = opendir(dir);
  if (!d) return err(mtCannotAccessDirectory, "calibration directory cannot be accessed");
  int calib = 0; struct dirent *e;
  while ((e = readdir(d))) if (ends_with(e->d_name, ".calib")) calib = 1;
  closedir(d);
  if (!calib) return err(mtCannotOpenCalibrationFile, "no calibration file (*.calib) for the attached camera");
  char path[4096]; snprintf(path, sizeof path, "%s/fake_path.txt", dir);
  FILE *fp = fopen(path, "r");
  if (!fp) return err(mtCannotOpenCalibrationFile, "fake: no fake_path.txt in the calibration directory");
  char line[1024];
  while (fgets(line, sizeof line, fp) && n_frames < MAXF) {
    if (line[0] == '#' || line[0] == '\n') continue;
    double *p = P[n_frames]; int seen;
    if (sscanf(line, "%lf %lf %lf %lf %lf %lf %lf %lf %d", &T[n_frames], p, p + 1, p + 2, p + 3, p + 4, p + 5, p + 6, &seen) == 9) {
      SEEN[n_frames++] = seen;
    }
  }
  fclose(fp);
  if (n_frames < 2) return err(mtCannotOpenCalibrationFile, "fake: fake_path.txt needs two frames or more");
  period = T[n_frames - 1] - T[0] + (T[1] - T[0]);
  attached = 1;
  epoch = mono();
  return mtOK;
}

void Cameras_Detach(void) { reset_all(); }
int Cameras_Count(void) { return attached ? 1 : 0; }
mtCompletionCode Cameras_ItemGet(int index, mtHandle *out) {
  if (!attached) return err(mtCameraNotInitialized, "Cameras_ItemGet: no camera attached");
  if (!out) return err(mtNullPointer, "Cameras_ItemGet: null pointer");
  if (index != 0) return err(mtInvalidIndex, "Cameras_ItemGet: invalid index");
  *out = CAMERA; return mtOK;
}
mtCompletionCode Camera_SerialNumberGet(mtHandle cam, int *out) {
  if (cam != CAMERA) return err(mtInvalidHandle, "Camera_SerialNumberGet: invalid camera handle");
  if (!out) return err(mtNullPointer, "Camera_SerialNumberGet: null pointer");
  *out = SERIAL; return mtOK;
}
mtCompletionCode Cameras_StreamingModeSet(mtStreamingModeStruct mode, int serial) {
  INJECT("Cameras_StreamingModeSet");
  if (!attached) return err(mtCameraNotInitialized, "Cameras_StreamingModeSet: no camera attached");
  if (serial != SERIAL) return err(mtParameterOutOfRange, "Cameras_StreamingModeSet: no camera with this serial number");
  if (mode.frame_type < 1 || mode.frame_type > 3 || mode.decimation < 1 || mode.decimation > 3 ||
      mode.bit_depth < 1 || mode.bit_depth > 2)
    return err(mtParameterOutOfRange, "Cameras_StreamingModeSet: streaming mode out of range");
  streaming = 1;
  if (!getenv("FAKE_MTC_MODE_STICKY")) mode_now = mode;  /* sticky: OK, but the camera keeps its mode */
  return mtOK;
}
mtCompletionCode Camera_StreamingModeGet(mtHandle cam, mtStreamingModeStruct *out) {
  INJECT("Camera_StreamingModeGet");
  if (cam != CAMERA) return err(mtInvalidHandle, "Camera_StreamingModeGet: invalid camera handle");
  if (!out) return err(mtNullPointer, "Camera_StreamingModeGet: null pointer");
  *out = mode_now; return mtOK;
}

static int cmpstr(const void *a, const void *b) { return strcmp((const char *)a, (const char *)b); }
mtCompletionCode Markers_LoadTemplates(char *dir) {
  INJECT("Markers_LoadTemplates");
  if (!dir) return err(mtNullPointer, "Markers_LoadTemplates: null directory");
  DIR *d = opendir(dir);
  if (!d) return err(mtCannotAccessDirectory, "marker templates directory cannot be accessed");
  struct dirent *e; n_markers = 0;
  while ((e = readdir(d)) && n_markers < MAXM)
    if (e->d_name[0] != '.' && e->d_type == DT_REG) snprintf(names[n_markers++], 256, "%s", e->d_name);
  closedir(d);
  qsort(names, n_markers, sizeof names[0], cmpstr);
  return mtOK;
}
int Markers_TemplatesCount(void) { return n_markers; }
mtCompletionCode Markers_TemplateItemGet(int index, mtHandle *out) {
  if (!out) return err(mtNullPointer, "Markers_TemplateItemGet: null pointer");
  int k = index - template_base;                        /* 1-based in the SDK (0-based when told) */
  if (k < 0 || k >= n_markers) return err(mtInvalidIndex, "Markers_TemplateItemGet: invalid index");
  *out = MARKER0 + k; return mtOK;
}
static int marker_index(mtHandle h) { return (h >= MARKER0 && h < MARKER0 + n_markers) ? (int)(h - MARKER0) : -1; }
mtCompletionCode Marker_NameGet(mtHandle h, char *buf, int size, int *len) {
  int k = marker_index(h);
  if (k < 0) return err(mtInvalidHandle, "Marker_NameGet: invalid marker handle");
  if (!buf) return err(mtNullPointer, "Marker_NameGet: null buffer");
  int n = (int)strlen(names[k]);
  if (n > size) return err(mtOutBufferTooSmall, "Marker_NameGet: buffer too small");
  memcpy(buf, names[k], n);                               /* the characters only: no NUL, */
  for (int i = n; i < size && i < n + 4; i++) buf[i] = '?';  /* and whatever follows is not the name */
  if (len) *len = n;
  return mtOK;
}

static int coll_index(mtHandle h) { int i = (int)(h - COLL0); return (i >= 0 && i < NH && coll_used[i]) ? i : -1; }
mtHandle Collection_New(void) {
  for (int i = 0; i < NH; i++) if (!coll_used[i]) { coll_used[i] = 1; coll_count[i] = 0; return COLL0 + i; }
  return 0;
}
mtCompletionCode Collection_Free(mtHandle h) {
  int i = coll_index(h); if (i < 0) return err(mtInvalidHandle, "Collection_Free: invalid handle");
  coll_used[i] = 0; return mtOK;
}
int Collection_Count(mtHandle h) { int i = coll_index(h); return i < 0 ? 0 : coll_count[i]; }
mtHandle Collection_Int(mtHandle h, int index) {          /* 1-based, as in the SDK */
  int i = coll_index(h);
  if (i < 0 || index < 1 || index > coll_count[i]) { err(mtInvalidIndex, "Collection_Int: invalid index"); return 0; }
  return coll_items[i][index - 1];
}

static int xf_index(mtHandle h) { int i = (int)(h - XF0); return (i >= 0 && i < NH && xf_used[i]) ? i : -1; }
mtHandle Xform3D_New(void) {
  for (int i = 0; i < NH; i++) if (!xf_used[i]) { xf_used[i] = 1; return XF0 + i; }
  return 0;
}
mtCompletionCode Xform3D_Free(mtHandle h) {
  int i = xf_index(h); if (i < 0) return err(mtInvalidHandle, "Xform3D_Free: invalid handle");
  xf_used[i] = 0; return mtOK;
}
mtCompletionCode Xform3D_ShiftGet(mtHandle h, double *out3) {
  int i = xf_index(h); if (i < 0) return err(mtInvalidHandle, "Xform3D_ShiftGet: invalid handle");
  if (!out3) return err(mtNullPointer, "Xform3D_ShiftGet: null pointer");
  memcpy(out3, xf_shift[i], sizeof xf_shift[i]); return mtOK;
}
mtCompletionCode Xform3D_RotQuaternionsGet(mtHandle h, double *out4) {
  int i = xf_index(h); if (i < 0) return err(mtInvalidHandle, "Xform3D_RotQuaternionsGet: invalid handle");
  if (!out4) return err(mtNullPointer, "Xform3D_RotQuaternionsGet: null pointer");
  memcpy(out4, xf_quat[i], sizeof xf_quat[i]); return mtOK;
}

static double frame_time(void) { return T[frame_i % n_frames] + loops * period; }
mtCompletionCode Cameras_GrabFrame(mtHandle cam) {
  INJECT("Cameras_GrabFrame");
  if (!attached) return err(mtCameraNotInitialized, "Cameras_GrabFrame: no camera attached");
  if (cam != 0 && cam != CAMERA) return err(mtInvalidHandle, "Cameras_GrabFrame: invalid camera handle");
  frame_i++;
  if (frame_i > 0 && frame_i % n_frames == 0) loops++;
  double wait = epoch + frame_time() - mono();
  if (wait > 0) { struct timespec ts = { (time_t)wait, (long)((wait - (time_t)wait) * 1e9) }; nanosleep(&ts, NULL); }
  grabbed = 1; processed = 0; return mtOK;
}
mtCompletionCode Markers_ProcessFrame(mtHandle cam) {
  INJECT("Markers_ProcessFrame");
  if (cam != 0 && cam != CAMERA) return err(mtInvalidHandle, "Markers_ProcessFrame: invalid camera handle");
  if (!grabbed) return err(mtDataNotAvailable, "Markers_ProcessFrame: no frame grabbed");
  processed = 1; return mtOK;
}
mtCompletionCode Markers_IdentifiedMarkersGet(mtHandle cam, mtHandle coll) {
  INJECT("Markers_IdentifiedMarkersGet");
  if (cam != 0 && cam != CAMERA) return err(mtInvalidHandle, "Markers_IdentifiedMarkersGet: invalid camera handle");
  int i = coll_index(coll); if (i < 0) return err(mtInvalidHandle, "Markers_IdentifiedMarkersGet: invalid collection");
  if (!processed) return err(mtDataNotAvailable, "Markers_IdentifiedMarkersGet: frame not processed");
  coll_count[i] = 0;
  if (SEEN[frame_i % n_frames]) for (int k = n_markers - 1; k >= 0; k--) coll_items[i][coll_count[i]++] = MARKER0 + k;
  return mtOK;
}
mtCompletionCode Marker_Marker2CameraXfGet(mtHandle marker, mtHandle cam, mtHandle xf, mtHandle *ident) {
  INJECT("Marker_Marker2CameraXfGet");
  int k = marker_index(marker); if (k < 0) return err(mtInvalidHandle, "Marker_Marker2CameraXfGet: invalid marker");
  if (cam != CAMERA) return err(mtInvalidHandle, "Marker_Marker2CameraXfGet: invalid camera handle");
  int i = xf_index(xf); if (i < 0) return err(mtInvalidHandle, "Marker_Marker2CameraXfGet: invalid xform");
  if (!ident) return err(mtNullPointer, "Marker_Marker2CameraXfGet: null pointer");
  if (!processed) return err(mtDataNotAvailable, "Marker_Marker2CameraXfGet: frame not processed");
  const double *p = P[frame_i % n_frames];
  if (!SEEN[frame_i % n_frames]) { *ident = 0; return mtOK; }
  xf_shift[i][0] = p[0] + 100.0 * k; xf_shift[i][1] = p[1]; xf_shift[i][2] = p[2];
  /* the SDK's quaternion: the conjugate of the marker -> camera rotation (true, in the path) */
  xf_quat[i][0] = -p[3]; xf_quat[i][1] = -p[4]; xf_quat[i][2] = -p[5]; xf_quat[i][3] = p[6];
  *ident = CAMERA; return mtOK;
}
mtCompletionCode Camera_FrameMTTimeSecsGet(mtHandle cam, double *out) {
  if (cam != CAMERA) return err(mtInvalidHandle, "Camera_FrameMTTimeSecsGet: invalid camera handle");
  if (!out) return err(mtNullPointer, "Camera_FrameMTTimeSecsGet: null pointer");
  if (!grabbed) return err(mtDataNotAvailable, "Camera_FrameMTTimeSecsGet: no frame grabbed");
  *out = frame_time() * (1.0 + drift_ppm * 1e-6); return mtOK;
}
