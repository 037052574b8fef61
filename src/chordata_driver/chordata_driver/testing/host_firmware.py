"""The valve firmware (firmware/chordata_valves) built for this PC and run on a pty (no rclpy).

`build(firmware_dir, exe)` compiles the sketch and its protocol core with g++ against the host
shim (firmware/host); HostFirmware(exe) starts it and reads its event log, so the tests can ask
it what FakeValveMCU answers: `port`, `snapshot()` -> (received, violations, counts), and, below
the protocol, `pwm` (the last duty written to each valve pin).
"""
import os
import shutil
import subprocess
import threading
import time
from pathlib import Path

from chordata_driver.testing.fake_valve_mcu import Received

NAK_WHY = {1: 'not a request type', 2: 'wrong channel count', 3: 'a value above the limit'}


def build(firmware_dir, exe, defines=()):
    """g++ the host executable; RuntimeError naming the compiler's complaint."""
    gxx = shutil.which('g++')
    if gxx is None:
        raise FileNotFoundError('g++ not found')
    fw = Path(firmware_dir)
    cmd = [gxx, '-std=c++11', '-O1', '-Wall', '-Wextra', '-Werror', '-DCHORDATA_HOST',
           *[f'-D{d}' for d in defines], f'-I{fw / "host"}', f'-I{fw / "chordata_valves"}',
           '-x', 'c++', str(fw / 'chordata_valves' / 'chordata_valves.ino'), '-x', 'none',
           str(fw / 'chordata_valves' / 'valve_firmware.cpp'), str(fw / 'host' / 'host_shim.cpp'),
           '-o', str(exe)]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode:
        raise RuntimeError(f'firmware host build failed:\n{" ".join(cmd)}\n{r.stderr}')
    return Path(exe)


class HostFirmware:
    def __init__(self, exe):
        self.exe = str(exe)
        self.received, self.violations, self.log = [], [], []
        self.counts = dict(requests=0, duplicates=0, seq_gaps=0, watchdog_vents=0, naks=0)
        self.pwm = {}
        self._lock = threading.Lock()
        self._last_seq = None
        self._synced = threading.Event()
        self.proc = None
        self.port = None

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    def start(self):
        # stdin stays open while we live: the firmware exits when it closes
        self.proc = subprocess.Popen([self.exe], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        first = self.proc.stdout.readline().split()
        if first[:1] != ['PORT']:
            raise RuntimeError(f'firmware host build did not report its port: {first}')
        self.port = first[1]
        threading.Thread(target=self._read, name='host-firmware', daemon=True).start()
        return self

    def stop(self):
        if self.proc is not None and self.proc.poll() is None:
            self.proc.stdin.close()
            try:
                self.proc.wait(timeout=2)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()

    def snapshot(self):
        """(received, violations, counts) including every event the firmware had printed by now."""
        self.sync()
        with self._lock:
            return list(self.received), list(self.violations), dict(self.counts)

    def sync(self, timeout=2.0):
        if self.proc is None or self.proc.poll() is not None:
            return
        self._synced.clear()
        self.proc.stdin.write('S')
        self.proc.stdin.flush()
        if not self._synced.wait(timeout):
            raise RuntimeError('firmware host build did not answer SYNC')

    def wait_for(self, pred, timeout=2.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if pred(self):
                return True
            time.sleep(0.005)
        return pred(self)

    def _read(self):
        for line in self.proc.stdout:
            what, *nums = line.split()
            if what == 'SYNC':
                self._synced.set()
                continue
            nums = [int(x) for x in nums]
            with self._lock:
                self.log.append(line.rstrip())
                self._event(what, nums)

    def _event(self, what, nums):
        if what == 'PWM':
            self.pwm[nums[0]] = nums[1]
            return
        if what == 'BAD':
            self.violations.append('malformed bytes on the wire (' + ('bad length' if nums[1] == 1 else
                                                                      'crc error') + ')')
            return
        if what == 'WDT':
            self.counts['watchdog_vents'] += 1
            return
        seq, code = nums[0], nums[1]
        self.counts['requests'] += 1
        if what == 'NAK':
            self.counts['naks'] += 1
            self.violations.append(f'frame seq {seq}: NAK {code} ({NAK_WHY.get(code, "?")})')
        elif what == 'DUP':
            self.counts['duplicates'] += 1
        elif what == 'RX':
            if self._last_seq is not None and seq != (self._last_seq + 1) & 0xFFFF:
                self.counts['seq_gaps'] += 1
            self._last_seq = seq
            self.received.append(Received(time.monotonic(), seq, code, tuple(c / 100 for c in nums[2:])))


def open_raw(port):
    """The slave side of a pty as a raw fd (for tests that speak bytes to the firmware)."""
    import tty
    fd = os.open(port, os.O_RDWR | os.O_NOCTTY)
    tty.setraw(fd)
    return fd
