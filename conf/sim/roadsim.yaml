name: roadsim        # closed-loop backend: the embedded roadsim world on its test roads
