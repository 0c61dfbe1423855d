"""Sensor feeds: NMEA 0183 framing, AIS and ARPA radar decoding, the feed bridge."""
