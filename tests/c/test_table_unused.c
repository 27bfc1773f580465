/* A second translation unit that includes the table header without using the
 * table: with -Wall -Wextra -Werror this must still build (firmware projects
 * include the header from more than one file). */
#include "omni_table.h"

int omni_table_wheels(void);

int omni_table_wheels(void)
{
    return OMNI_TABLE_WHEELS;
}
