"""GoPro GPMF telemetry: reader (klv, streams, source), GPS track (gps, gpx), verification of a
VO path against GPS and gyro (verify), and its plot/files (plots)."""
