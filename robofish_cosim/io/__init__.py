"""Files in and out, and the live view: MCAP traces written (`trace`, the file `mcap_file`, every topic in
`channels`) and read (`trace_reader`, `trace_text`), the 3D scene (`scene`; played back by `scene_playback`),
the live view on 127.0.0.1 (`live`), SSP export (`ssp`; what goes in: `ssp_system`, its
XML: `ssp_xml`)."""
