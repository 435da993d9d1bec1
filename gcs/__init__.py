"""mfswarm's ground station: a Textual terminal UI to watch the swarm and pick primitives.

Run it with ``mfswarm gcs [--connect URL] [--swarm URL] [--repertoire FILE]`` or, with a simulated
swarm, ``mfswarm demo [--vehicles 10] [--speed X] [--headless]``. Press ``?`` for every key.

Modules:

* :mod:`gcs.link` — the ground station's MAVLink link (sysid 255, compid 190) on
  :mod:`mfbase.mavlink` (URL parsing, UDP or serial, the ``.tlog`` writer);
* :mod:`gcs.fleet` — the fleet model built from MAVLink (health buckets, link quality, acks);
* :mod:`gcs.commands` — commands, acknowledgement sweeps (broadcast, then targeted retries) and
  the JSON-lines audit log;
* :mod:`gcs.query` — the intent query grammar ("network >= 0.7, most exploration");
* :mod:`gcs.live` — live behaviour descriptors of the flying swarm (MODEL 6 on the ground);
* :mod:`gcs.repertoire_view` — the repertoire browser and its query / label dialogs;
* :mod:`gcs.widgets` — the fleet table, the braille map and the small panels;
* :mod:`gcs.app` — the application; :mod:`gcs.cli` — the ``gcs`` and ``demo`` subcommands.

Links: the vehicles' autopilot telemetry arrives on ``--connect`` (commands to the autopilots,
compid 1, go back there, to the address each vehicle is heard from); with ``--swarm`` the GCS is
also a member of the swarm network, where the onboard nodes (compid 191) take their commands
(select primitive MAV_CMD_USER_1, engage MAV_CMD_USER_2) and share emitter predictions.
"""
