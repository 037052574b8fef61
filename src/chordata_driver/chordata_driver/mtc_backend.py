"""Tracker backend: a ClaroNav MicronTracker through its C library libMTC.so, with ctypes (no rclpy).

The call sequence of the SDK (MTC.h, built with _LINUX64):
  open:   Cameras_AttachAvailableCameras(calibration_dir), Cameras_ItemGet(0, &camera),
          Camera_SerialNumberGet, Cameras_StreamingModeSet(mode, serial) (MTC 4; skipped when
          streaming_mode is empty, the default), Camera_StreamingModeGet (when the library has it:
          the mode the camera really runs, reported), Markers_LoadTemplates(marker_dir), the
          marker found by name among Markers_TemplateItemGet / Marker_NameGet, ResetMTTime.
  frame:  Cameras_GrabFrame(0) (blocks until the next frame), Markers_ProcessFrame(0),
          Markers_IdentifiedMarkersGet(0, collection), then for our marker
          Marker_Marker2CameraXfGet(marker, camera, xform, &identifying_camera),
          Xform3D_ShiftGet (mm), Xform3D_RotQuaternionsGet (x, y, z, w),
          Camera_FrameMTTimeSecsGet (s since ResetMTTime).
  close:  Collection_Free, Xform3D_Free, Cameras_Detach.
Every return code is checked; an error names the call, the code and MTLastErrorString().

The SDK's conventions, as its users found them (IGSTK, cisst/saw, the Air-Surgical ROS driver,
pyMT4), and what this backend does about each:
  - template indices: IGSTK fixed its loop to 1..Markers_TemplatesCount() (1-based, like
    Collection_Int); template_index_base 'auto' (default) scans 0..count and skips the index the
    SDK refuses at either end, so either base finds the marker by its name;
  - Marker_NameGet: the name is the returned count of characters (no NUL is promised);
  - Xform3D_RotQuaternionsGet gives the conjugate of the marker -> camera rotation (IGSTK negates
    the vector part, Air-Surgical inverts the transform first, cisst transposes the matrix):
    rotation 'conjugate' (default) negates the vector part so that Frame.quaternion_xyzw turns
    marker coordinates into camera coordinates; 'as_read' keeps the SDK's numbers;
  - the streaming-mode enums differ between public bindings (Dec41 = 3 or 4): nothing is set by
    default; the mode the camera runs is read back and reported.
"""
import ctypes
import os
import time

import numpy as np

from chordata_driver.tracker_core import Frame, TrackerBackend

MT_OK = 0
MT_MAX_STRING_LENGTH = 400


class MTCError(RuntimeError):
    """A libMTC call failed; the message names the call."""


class StreamingMode(ctypes.Structure):
    _fields_ = [('frame_type', ctypes.c_int), ('decimation', ctypes.c_int), ('bit_depth', ctypes.c_int)]


class MtcTrackerBackend(TrackerBackend):
    TEMPLATE_BASES = ('auto', '0', '1')
    ROTATIONS = ('conjugate', 'as_read')

    def __init__(self, library, calibration_dir, marker_dir, marker_name, streaming_mode=(),
                 handle_bits=64, template_index_base='auto', rotation='conjugate'):
        super().__init__()
        for name, value in (('mtc.library', library), ('mtc.calibration_dir', calibration_dir),
                            ('mtc.marker_dir', marker_dir), ('mtc.marker_name', marker_name)):
            if not value:
                raise ValueError(f'mtc backend: parameter {name} is required (no default)')
        for name, d in (('mtc.calibration_dir', calibration_dir), ('mtc.marker_dir', marker_dir)):
            if not os.path.isdir(d):
                raise ValueError(f'mtc backend: {name} {d!r} is not a directory')
        if handle_bits not in (32, 64):
            raise ValueError(f'mtc backend: mtc.handle_bits must be 32 or 64, got {handle_bits}')
        if len(streaming_mode) not in (0, 3):
            raise ValueError('mtc backend: mtc.streaming_mode needs 3 integers (frame type, decimation, '
                             f'bit depth) or none, got {list(streaming_mode)}')
        if str(template_index_base) not in self.TEMPLATE_BASES:
            raise ValueError(f'mtc backend: mtc.template_index_base must be one of {self.TEMPLATE_BASES}, '
                             f'got {template_index_base!r}')
        if rotation not in self.ROTATIONS:
            raise ValueError(f'mtc backend: mtc.rotation must be one of {self.ROTATIONS}, got {rotation!r}')
        self.template_index_base, self.rotation = str(template_index_base), rotation
        self.library, self.calibration_dir, self.marker_dir = library, calibration_dir, marker_dir
        self.marker_name, self.streaming_mode = marker_name, list(streaming_mode)
        self._H = ctypes.c_ssize_t if handle_bits == 64 else ctypes.c_int
        self._lib = None
        self._opened = False
        self.stats = dict(grabs=0, not_identified=0)
        self.info = dict(streaming_mode='not read', template_index='')

    # -- binding ---------------------------------------------------------------------------
    def _bind(self):
        try:
            lib = ctypes.CDLL(self.library)
        except OSError as e:
            raise MTCError(f'mtc backend: cannot load {self.library}: {e}') from e
        H, I, D, C = self._H, ctypes.c_int, ctypes.c_double, ctypes.c_char_p   # noqa: E741 - the C types, short
        P = ctypes.POINTER
        sigs = {
            'MTLastErrorString': ([], C), 'ResetMTTime': ([], None),
            'Cameras_AttachAvailableCameras': ([C], I), 'Cameras_Detach': ([], None),
            'Cameras_Count': ([], I), 'Cameras_ItemGet': ([I, P(H)], I),
            'Camera_SerialNumberGet': ([H, P(I)], I),
            'Markers_LoadTemplates': ([C], I), 'Markers_TemplatesCount': ([], I),
            'Markers_TemplateItemGet': ([I, P(H)], I), 'Marker_NameGet': ([H, C, I, P(I)], I),
            'Collection_New': ([], H), 'Collection_Free': ([H], I), 'Collection_Count': ([H], I),
            'Collection_Int': ([H, I], H), 'Xform3D_New': ([], H), 'Xform3D_Free': ([H], I),
            'Cameras_GrabFrame': ([H], I), 'Markers_ProcessFrame': ([H], I),
            'Markers_IdentifiedMarkersGet': ([H, H], I),
            'Marker_Marker2CameraXfGet': ([H, H, H, P(H)], I),
            'Xform3D_ShiftGet': ([H, P(D)], I), 'Xform3D_RotQuaternionsGet': ([H, P(D)], I),
            'Camera_FrameMTTimeSecsGet': ([H, P(D)], I),
        }
        if self.streaming_mode:
            sigs['Cameras_StreamingModeSet'] = ([StreamingMode, I], I)
        if hasattr(lib, 'Camera_StreamingModeGet'):           # MTC 4; optional
            lib.Camera_StreamingModeGet.argtypes = [H, P(StreamingMode)]
            lib.Camera_StreamingModeGet.restype = I
        for name, (args, res) in sigs.items():
            try:
                f = getattr(lib, name)
            except AttributeError:
                raise MTCError(f'mtc backend: {self.library} has no function {name} '
                               '(not a MicronTracker libMTC.so, or another SDK version)') from None
            f.argtypes, f.restype = args, res
        return lib

    def _check(self, call, code):
        if code != MT_OK:
            msg = self._lib.MTLastErrorString()
            raise MTCError(f'mtc backend: {call} failed with code {code}: '
                           f'{msg.decode(errors="replace") if msg else "no message"}')

    # -- TrackerBackend --------------------------------------------------------------------
    def open(self):
        self._lib = lib = self._bind()
        self._check('Cameras_AttachAvailableCameras',
                    lib.Cameras_AttachAvailableCameras(self.calibration_dir.encode()))
        self._opened = True
        if lib.Cameras_Count() < 1:
            raise MTCError('mtc backend: Cameras_AttachAvailableCameras found no camera')
        self._camera = self._H()
        self._check('Cameras_ItemGet', lib.Cameras_ItemGet(0, ctypes.byref(self._camera)))
        serial = ctypes.c_int()
        self._check('Camera_SerialNumberGet', lib.Camera_SerialNumberGet(self._camera, ctypes.byref(serial)))
        if self.streaming_mode:
            self._check('Cameras_StreamingModeSet',
                        lib.Cameras_StreamingModeSet(StreamingMode(*self.streaming_mode), serial.value))
        self.info['streaming_mode'] = self._read_streaming_mode()
        self._check('Markers_LoadTemplates', lib.Markers_LoadTemplates(self.marker_dir.encode()))
        self._marker = self._find_marker()
        self._coll = lib.Collection_New()
        self._xf = lib.Xform3D_New()
        t0 = time.time()
        lib.ResetMTTime()
        self.epoch_s = 0.5 * (t0 + time.time())
        self.serial_number = serial.value

    def _read_streaming_mode(self):
        """'[frame type, decimation, bit depth]' the camera runs (the SDK's numbers), or why not."""
        get = getattr(self._lib, 'Camera_StreamingModeGet', None)
        if get is None:
            return 'unknown (no Camera_StreamingModeGet)'
        mode = StreamingMode()
        self._check('Camera_StreamingModeGet', get(self._camera, ctypes.byref(mode)))
        got = [mode.frame_type, mode.decimation, mode.bit_depth]
        if self.streaming_mode and got != self.streaming_mode:
            raise MTCError(f'mtc backend: Cameras_StreamingModeSet({self.streaming_mode}) returned OK but the '
                           f'camera runs {got}: check mtc.streaming_mode against your MTC.h')
        return str(got)

    def _find_marker(self):
        """The template handle named marker_name.  The indices tried depend on template_index_base:
        '1': 1..count (the SDK's users), '0': 0..count-1, 'auto': 0..count, where a refusal at
        either end (the index the SDK does not count from) is skipped, not an error."""
        lib, names = self._lib, []
        count = lib.Markers_TemplatesCount()
        base = self.template_index_base
        indices = {'0': range(count), '1': range(1, count + 1), 'auto': range(count + 1)}[base]
        for i in indices:
            h = self._H()
            code = lib.Markers_TemplateItemGet(i, ctypes.byref(h))
            if code != MT_OK and base == 'auto' and i in (0, count):
                continue
            self._check('Markers_TemplateItemGet', code)
            name = self._marker_name(h)
            names.append(name)
            if name == self.marker_name:
                self.info['template_index'] = f'{i} of {count} (template_index_base {base})'
                return h.value
        raise MTCError(f'mtc backend: marker {self.marker_name!r} is not among the templates in '
                       f'{self.marker_dir}: {names or "none"}')

    def _marker_name(self, handle):
        """Marker_NameGet: the returned count of characters (the buffer holds no promised NUL)."""
        buf = ctypes.create_string_buffer(MT_MAX_STRING_LENGTH)
        n = ctypes.c_int(-1)
        self._check('Marker_NameGet', self._lib.Marker_NameGet(handle, buf, MT_MAX_STRING_LENGTH, ctypes.byref(n)))
        if not 0 <= n.value <= MT_MAX_STRING_LENGTH:
            raise MTCError(f'mtc backend: Marker_NameGet returned a length of {n.value}')
        return buf.raw[:n.value].decode(errors='replace')

    def read_frame(self, timeout_s=None):
        """Grab and process one frame (blocks for about a camera period; timeout_s is not used)."""
        lib = self._lib
        self._check('Cameras_GrabFrame', lib.Cameras_GrabFrame(0))
        self.stats['grabs'] += 1
        self._check('Markers_ProcessFrame', lib.Markers_ProcessFrame(0))
        self._check('Markers_IdentifiedMarkersGet', lib.Markers_IdentifiedMarkersGet(0, self._coll))
        t = ctypes.c_double()
        self._check('Camera_FrameMTTimeSecsGet', lib.Camera_FrameMTTimeSecsGet(self._camera, ctypes.byref(t)))
        ours = [lib.Collection_Int(self._coll, j) for j in range(1, lib.Collection_Count(self._coll) + 1)]
        if self._marker not in ours:
            return Frame(t.value, False)
        ident = self._H()
        self._check('Marker_Marker2CameraXfGet',
                    lib.Marker_Marker2CameraXfGet(self._marker, self._camera, self._xf, ctypes.byref(ident)))
        if ident.value == 0:                     # identified, but not registered with our camera
            self.stats['not_identified'] += 1
            return Frame(t.value, False)
        shift, quat = (ctypes.c_double * 3)(), (ctypes.c_double * 4)()
        self._check('Xform3D_ShiftGet', lib.Xform3D_ShiftGet(self._xf, shift))
        self._check('Xform3D_RotQuaternionsGet', lib.Xform3D_RotQuaternionsGet(self._xf, quat))
        q = np.array(quat[:])
        if self.rotation == 'conjugate':          # the SDK's rotation is camera -> marker
            q[:3] = -q[:3]
        return Frame(t.value, True, np.array(shift[:]), q)

    def close(self):
        if self._lib is not None and self._opened:
            if getattr(self, '_coll', 0):
                self._lib.Collection_Free(self._coll)
            if getattr(self, '_xf', 0):
                self._lib.Xform3D_Free(self._xf)
            self._lib.Cameras_Detach()
            self._opened = False
