"""The contracts between the parts: names and file formats that training/, study/ and app/
all speak. Only pydantic and the standard library, so any layer (the server included) may
import it without pulling in the simulator."""
