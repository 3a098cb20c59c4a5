"""Field captures: pcap/pcapng reading, TCP reassembly, connection flows, and
`sources.read_records`, which reads any supported file.
"""
