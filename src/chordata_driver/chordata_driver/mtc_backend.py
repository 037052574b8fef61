"""Tracker backend: a ClaroNav MicronTracker through its C library libMTC.so, with ctypes (no rclpy).

The call sequence of the SDK (MTC.h, built with _LINUX64):
  open:   Cameras_AttachAvailableCameras(calibration_dir), Cameras_ItemGet(0, &camera),
          Camera_SerialNumberGet, Cameras_StreamingModeSet(mode, serial) (MTC 4; skipped when
          streaming_mode is empty), Markers_LoadTemplates(marker_dir), the marker found by name
          among Markers_TemplateItemGet / Marker_NameGet, ResetMTTime (device time 0 = now).
  frame:  Cameras_GrabFrame(0) (blocks until the next frame), Markers_ProcessFrame(0),
          Markers_IdentifiedMarkersGet(0, collection), then for our marker
          Marker_Marker2CameraXfGet(marker, camera, xform, &identifying_camera),
          Xform3D_ShiftGet (mm), Xform3D_RotQuaternionsGet (x, y, z, w),
          Camera_FrameMTTimeSecsGet (s since ResetMTTime).
  close:  Collection_Free, Xform3D_Free, Cameras_Detach.
Every return code is checked; an error names the call, the code and MTLastErrorString().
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
    def __init__(self, library, calibration_dir, marker_dir, marker_name, streaming_mode=(3, 3, 2),
                 handle_bits=64):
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
        self.library, self.calibration_dir, self.marker_dir = library, calibration_dir, marker_dir
        self.marker_name, self.streaming_mode = marker_name, list(streaming_mode)
        self._H = ctypes.c_ssize_t if handle_bits == 64 else ctypes.c_int
        self._lib = None
        self._opened = False
        self.stats = dict(grabs=0, not_identified=0)

    # -- binding ---------------------------------------------------------------------------
    def _bind(self):
        try:
            lib = ctypes.CDLL(self.library)
        except OSError as e:
            raise MTCError(f'mtc backend: cannot load {self.library}: {e}') from e
        H, I, D, C = self._H, ctypes.c_int, ctypes.c_double, ctypes.c_char_p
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
        self._check('Markers_LoadTemplates', lib.Markers_LoadTemplates(self.marker_dir.encode()))
        self._marker = self._find_marker()
        self._coll = lib.Collection_New()
        self._xf = lib.Xform3D_New()
        t0 = time.time()
        lib.ResetMTTime()
        self.epoch_s = 0.5 * (t0 + time.time())
        self.serial_number = serial.value

    def _find_marker(self):
        lib, names = self._lib, []
        buf = ctypes.create_string_buffer(MT_MAX_STRING_LENGTH)
        for i in range(lib.Markers_TemplatesCount()):
            h = self._H()
            self._check('Markers_TemplateItemGet', lib.Markers_TemplateItemGet(i, ctypes.byref(h)))
            n = ctypes.c_int()
            self._check('Marker_NameGet', lib.Marker_NameGet(h, buf, MT_MAX_STRING_LENGTH, ctypes.byref(n)))
            names.append(buf.value.decode(errors='replace'))
            if names[-1] == self.marker_name:
                return h.value
        raise MTCError(f'mtc backend: marker {self.marker_name!r} is not among the templates in '
                       f'{self.marker_dir}: {names or "none"}')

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
        return Frame(t.value, True, np.array(shift[:]), np.array(quat[:]))

    def close(self):
        if self._lib is not None and self._opened:
            if getattr(self, '_coll', 0):
                self._lib.Collection_Free(self._coll)
            if getattr(self, '_xf', 0):
                self._lib.Xform3D_Free(self._xf)
            self._lib.Cameras_Detach()
            self._opened = False
