"""collect: cameras, calibration, detections, the box, and the MCAP recording format (the first stage).

What other stages may use (everything else in ``collect`` is private to it):

- recordings: :class:`Recording`, :class:`RecordingWriter`, :func:`open_recording`, :class:`Message`,
  :class:`RecordingError`; the stream readers ``read_*`` (:mod:`collect.streams`); :mod:`topics`;
  :func:`joint_state_message` and the timestamp of every message, :func:`stamp` (:mod:`collect.messages`);
- the capture loop for live consumers: :func:`record`, :class:`RecorderConfig`, :class:`PairResult`
  (:mod:`collect.recorder`), and the rig options every live command shares: :func:`add_rig_options`,
  :func:`open_rig`, :func:`status_printer`, :func:`stop_on_signals` (:mod:`collect.cli_rig`);
  :func:`health_message`; the interface every hand detector implements, :class:`HandDetector`;
- the cue protocol: :class:`Protocol`, :class:`CueSpec`, :class:`Motion`, :func:`default_protocol`,
  :func:`all_type1`, :func:`all_type2`; the running schedule :class:`CueScheduler` (``record(schedule=...)``,
  cues appended to a running session), :class:`ScheduledCue` and the cue page :class:`CueDisplay`
  (:mod:`collect.cue_display`);
- the simulated live rig (:mod:`collect.synth.live_rig`): :func:`simulated_rig`, :class:`SimulatedRig`,
  :class:`LiveUser` (a simulated user reacting to the cue events);
- the live view in Foxglove (:mod:`collect.foxglove_live`): :func:`add_foxglove_options`,
  :func:`foxglove_from_args`, :func:`foxglove_server`, :class:`FoxgloveTap` (a ``tap`` for the writer);
- geometry: :func:`triangulate` ((C, N, 2) pixels -> (N, 3) metres, world frame); the hand skeleton
  :data:`BONES`; :func:`frame_view` (points a viser page's camera at what it shows);
- the synthetic benchmark (:mod:`collect.synth`): :func:`generate` (its sizes :class:`GeneratorConfig`),
  :class:`GenerateResult`, :data:`GENERATOR_VERSION`, :func:`default_rig`, :class:`SensingSpec`, :func:`sense_hand`,
  :class:`SimulatedUser`, :func:`sample_users`, the style families :data:`FAMILIES` (the default cycle),
  :data:`CONTEXT_FAMILIES` (maps only a user's own clips reveal) and :data:`ALL_FAMILIES`.
"""

from typing import TYPE_CHECKING

from cchp.core.public import lazy_getattr

if TYPE_CHECKING:  # the face: the names other stages may use (lazy_getattr reads them at run time)
    from collect import topics as topics
    from collect.cli_rig import (
        add_rig_options as add_rig_options, open_rig as open_rig, status_printer as status_printer,
        stop_on_signals as stop_on_signals)
    from collect.detectors.base import HandDetector as HandDetector
    from collect.cue_display import CueDisplay as CueDisplay, CueScheduler as CueScheduler, ScheduledCue as ScheduledCue
    from collect.foxglove_live import (
        FoxgloveTap as FoxgloveTap, add_foxglove_options as add_foxglove_options,
        foxglove_from_args as foxglove_from_args, foxglove_server as foxglove_server)
    from collect.hand_topology import BONES as BONES
    from collect.messages import (
        health_message as health_message, joint_state_message as joint_state_message, stamp as stamp)
    from collect.protocol import (
        CueSpec as CueSpec, Motion as Motion, Protocol as Protocol, all_type1 as all_type1, all_type2 as all_type2,
        default_protocol as default_protocol)
    from collect.recorder import PairResult as PairResult, RecorderConfig as RecorderConfig, record as record
    from collect.mcap_parse import RecordingError as RecordingError
    from collect.mcap_reader import Message as Message, Recording as Recording, open_recording as open_recording
    from collect.recording import RecordingWriter as RecordingWriter
    from collect.streams import (
        BoxTrackArrays as BoxTrackArrays, CueEvent as CueEvent, read_box_track as read_box_track,
        read_cues as read_cues, read_hand2d as read_hand2d, read_hand3d as read_hand3d,
        read_truth_hand as read_truth_hand, read_truth_style as read_truth_style, read_truth_twist as read_truth_twist)
    from collect.synth.generate import (
        GENERATOR_VERSION as GENERATOR_VERSION, GenerateResult as GenerateResult, GeneratorConfig as GeneratorConfig,
        generate as generate)
    from collect.synth.live_rig import (
        LiveUser as LiveUser, SimulatedRig as SimulatedRig, simulated_rig as simulated_rig)
    from collect.synth.rig import default_rig as default_rig
    from collect.synth.sensing import SensingSpec as SensingSpec, sense_hand as sense_hand
    from collect.synth.styles import (
        ALL_FAMILIES as ALL_FAMILIES, CONTEXT_FAMILIES as CONTEXT_FAMILIES, FAMILIES as FAMILIES)
    from collect.synth.users import SimulatedUser as SimulatedUser, sample_users as sample_users
    from collect.triangulation import triangulate as triangulate
    from collect.viser_camera import frame_view as frame_view

if not TYPE_CHECKING:  # a type checker sees only the names above
    __getattr__ = lazy_getattr(__name__)
