"""Port 6's sweep-angle streams, as ``crtp_localization_service.c`` sends them.

``lighthouse_core.c``'s ``usePulseResult`` hands every station whose second
sweep came, once its calibration is known (its geometry need not be: this is
how a room's geometry gets estimated), to ``locSrvSendLighthouseAngle``: the
angles corrected with the Crazyflie's calibration, converted to the LH1 form
(``convertV2AnglesToV1Angles``), which overwrites a sensor's entry only when
both its sweeps were seen, so a sensor missed sends what it held before.

- ``locSrv.enLhAngleStream``: one ``LH_ANGLE_STREAM`` packet per such station
  (``locSrvSendLighthouseAngleSingleBs``).
- ``locSrv.enLhMtchStm`` (2026.08; 2021.06 has no matched stream): the stations
  seen within ``maxTimeLhMtchStm`` ms of a group's first form the group, each
  once, at most four (``LH_MATCHED_STREAM_MAX_BS_COUNT``); the first station
  after the group's end time closes it, and it is sent when it holds at least
  ``minBsLhMtchStm`` stations and its end is less than 500 ms old
  (``LH_MATCHED_STREAM_MAX_PENDING_TIME_MS``), then the group id goes on
  (four bits on the wire). The parameter counts the groups still to send: 255
  sends for ever, and at zero the firmware sets it to 0 itself and tells the
  client (a parameter update, as ``paramSetInt`` does).

Which build's rules apply is the Crazyflie's ``build`` (``registry.DATASET_BUILD``
for the 2021 firmware, else 2026.08's), read when the service is made.
"""
from __future__ import annotations

import numpy as np

from lhlink.protocol import angle_stream
from lhlink.protocol.crtp import Localization, Packet, Port
from lhlink.protocol.lighthouse_mem import MAX_STATIONS

from ...estimate.calibration import correct, lh2_to_lh1
from ...estimate.constants import LH2, N_SENSORS
from ...estimate.registry import DATASET_BUILD
from .param import ParamService

SINGLE, MATCHED = "locSrv.enLhAngleStream", "locSrv.enLhMtchStm"
MAX_TIME, MIN_STATIONS = "locSrv.maxTimeLhMtchStm", "locSrv.minBsLhMtchStm"
MATCHED_MAX_STATIONS = 4  # LH_MATCHED_STREAM_MAX_BS_COUNT
MATCHED_MAX_PENDING_MS = 500  # LH_MATCHED_STREAM_MAX_PENDING_TIME_MS
CONTINUOUS = 255  # enLhMtchStm: send groups until told otherwise
U32 = 1 << 32


class AngleStreams:
    """The localization service's angle streams of one boot of the Crazyflie: ``send(t_us,
    station, raw)`` is ``locSrvSendLighthouseAngle`` for one station's raw angles
    ``(sensor, sweep)`` (NaN where missed); what it sends goes to ``outbox``."""

    def __init__(self, params, memory, system_type, outbox: list, build: str | None):
        self.params = params  # the parameter registry
        self.memory = memory  # the Lighthouse memory: the calibrations the deck corrects with
        self.system_type = system_type  # () -> the deck's lighthouse.systemType
        self.outbox = outbox
        self.build = build
        self.matched = build != DATASET_BUILD and params.by_name(MATCHED) is not None
        self.carry = build != DATASET_BUILD  # num.c's single2half (angle_stream)
        self._vars = {name: params.by_name(name) for name in (SINGLE, MATCHED, MAX_TIME, MIN_STATIONS)}
        # baseStationMeasurementsLh1: each sensor's LH1-form corrected angles (zeroed at boot)
        self._lh1 = np.zeros((MAX_STATIONS, N_SENSORS, 2), np.float32)
        self._group: list[tuple[int, np.ndarray]] = []  # (station, its angles when it joined)
        self._group_end_ms = 0
        self._group_id = 0

    def _value(self, name: str) -> int:
        var = self._vars[name]
        return int(var.get()) if var is not None else 0

    @property
    def active(self) -> bool:
        return bool(self._value(SINGLE)) or (self.matched and self._value(MATCHED) > 0)

    def send(self, t_us: int, station: int, raw: np.ndarray) -> None:
        """``usePulseResult`` at a station's second sweep: corrected, converted, sent."""
        if not self.active or not 0 <= station < self.memory.stations:  # past the build's: dropped
            return
        if not np.isfinite(raw[:, 1]).any():
            return  # no second sweep: usePulseResult goes no further
        calibration = self.memory.calibrations[station]
        if not calibration.valid:
            return  # pulseProcessorApplyCalibration: nothing without calibration data
        both = np.isfinite(raw).all(axis=1)
        if both.any():
            system = self.system_type()
            calib = np.broadcast_to(np.array([s.values() for s in calibration.sweeps], np.float32),
                                    (int(both.sum()), 2, 7))
            corrected = correct(raw[both], calib, system)
            self._lh1[station, both] = lh2_to_lh1(corrected) if system == LH2 else corrected
        angles = self._lh1[station]
        if self._value(SINGLE):
            self.outbox.append(self._packet(angle_stream.dumps(station, angles, carry=self.carry)))
        if self.matched and self._value(MATCHED) > 0:
            self._matched(station, angles, (t_us // 1000) % U32)

    def _matched(self, station: int, angles: np.ndarray, now_ms: int) -> None:
        """``locSrvSendLighthouseAngleMatchedBs``."""
        if now_ms > self._group_end_ms:
            count = len(self._group)
            if count >= self._value(MIN_STATIONS) and \
                    (now_ms - self._group_end_ms) % U32 < MATCHED_MAX_PENDING_MS:
                group = (self._group_id & angle_stream.MAX_GROUP_ID, count)
                for member, member_angles in self._group:
                    self.outbox.append(self._packet(angle_stream.dumps(
                        member, member_angles, group, carry=self.carry)))
                self._group_id = (self._group_id + 1) % 256
                self._count_down()
            self._group = []
            self._group_end_ms = (now_ms + self._value(MAX_TIME)) % U32
        if any(member == station for member, _ in self._group):
            return  # a station once per group
        if len(self._group) < MATCHED_MAX_STATIONS:
            self._group.append((station, angles.copy()))

    def _count_down(self) -> None:
        var = self._vars[MATCHED]
        left = int(var.get())
        if 0 < left != CONTINUOUS:
            var.set(left - 1)
            if left == 1:  # paramSetInt: the client hears of it
                self.outbox.append(ParamService.value_updated(self.params, var))

    @staticmethod
    def _packet(payload: bytes) -> Packet:
        return Packet(Port.LOCALIZATION, Localization.GENERIC, payload)
